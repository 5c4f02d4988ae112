"""Diffuse albedo and emitted radiance of a Blender material, read from its node tree.

The engine needs, per material, the albedo that Cycles' Diffuse COLOR pass would show and the
emitted radiance (strength * color). We read Principled BSDF, Diffuse BSDF and Emission nodes,
combined through Add and Mix Shader (constant factor) and Reroute nodes. The color of a BSDF may
come from one color source: an Image Texture node (its image, interpolation, extension and UV
map) or a Color Attribute node, directly or through Mix / Multiply / Add color nodes with
constants and RGB nodes. Everything is linear in that source, so a material is
`albedo = clip(gain * source + bias)` (`ColorSource`, see addon/core/textures.py). A color
input we cannot follow falls back to the socket's own default value with a warning; a shader
graph we cannot read at all (groups, other BSDFs) falls back to the material's viewport color
(`Material.diffuse_color`); both warnings name the material, so a bake never silently uses a
made-up color.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.scene import MAX_EMISSION, above_max_emission

DEFAULT_ALBEDO = (0.8, 0.8, 0.8)  # Cycles' surface without a material is a grey 0.8 diffuse

# Principled BSDF: the diffuse layer sits under a dielectric specular layer. Cycles scales the
# diffuse weight by 1 - E_spec, the specular layer's directional albedo seen along the normal
# (a bake "looks" along the normal), so the COLOR pass of base color c is c * factor.
# Measured: base color 0.6 at the defaults (roughness 0.5, IOR 1.5, Specular IOR Level 0.5)
# gives 0.5776, i.e. factor 0.9627 (the table's entry at roughness 0.5, IOR 1.5).
SPECULAR_FACTOR_DEFAULT = 0.9627

# The factor over roughness x IOR (Specular IOR Level 0.5, base color 0.6, all else default),
# measured with Cycles' COLOR pass: `table/ratio_a` and `table/ratio_b` of
# tests/reference/data/principled_color.npz (tests/reference/render_cycles.py), averaged over the
# two halves and the color channels (they agree to 1e-7). At roughness 0 it is exactly 1 - F0.
PRINCIPLED_TABLE_ROUGHNESS = (0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1)
PRINCIPLED_TABLE_IOR = (1, 1.1, 1.2, 1.33, 1.45, 1.5, 1.6, 1.8, 2, 2.5, 3)
PRINCIPLED_TABLE_FACTOR = (  # [roughness][ior]
    (1.00000, 0.99773, 0.99174, 0.97994, 0.96626, 0.96000,
     0.94675, 0.91837, 0.88889, 0.81633, 0.75000),
    (1.00000, 0.99773, 0.99174, 0.97994, 0.96627, 0.96001,
     0.94675, 0.91838, 0.88891, 0.81636, 0.75005),
    (1.00000, 0.99774, 0.99175, 0.97999, 0.96635, 0.96011,
     0.94690, 0.91862, 0.88924, 0.81691, 0.75077),
    (1.00000, 0.99776, 0.99185, 0.98026, 0.96683, 0.96069,
     0.94769, 0.91986, 0.89095, 0.81968, 0.75439),
    (1.00000, 0.99785, 0.99221, 0.98119, 0.96845, 0.96262,
     0.95028, 0.92383, 0.89632, 0.82823, 0.76548),
    (1.00000, 0.99808, 0.99307, 0.98331, 0.97202, 0.96684,
     0.95589, 0.93233, 0.90772, 0.84622, 0.78881),
    (1.00000, 0.99845, 0.99442, 0.98654, 0.97740, 0.97320,
     0.96428, 0.94497, 0.92463, 0.87300, 0.82374),
    (1.00000, 0.99887, 0.99591, 0.99010, 0.98331, 0.98017,
     0.97347, 0.95884, 0.94323, 0.90278, 0.86308),
    (1.00000, 0.99923, 0.99720, 0.99318, 0.98842, 0.98621,
     0.98147, 0.97098, 0.95963, 0.92950, 0.89903),
)


@dataclass(frozen=True)
class ColorSource:
    """Where a textured albedo comes from: albedo = clip(gain * value + bias, 0, 1).

    - `kind`: "IMAGE" (an Image Texture node) or "ATTRIBUTE" (a Color Attribute node).
    - `image`: the `bpy.types.Image` (IMAGE); `interpolation`, `extension`: the node's.
    - `uv_map`: the UV map the node reads ("" = the mesh's default, the active render map).
    - `attribute`: the color attribute's name (ATTRIBUTE; "" = the active render one).
    - `gain`, `bias`: RGB.
    """

    kind: str
    gain: tuple[float, float, float]
    bias: tuple[float, float, float]
    image: object = None
    interpolation: str = "Linear"
    extension: str = "REPEAT"
    uv_map: str = ""
    attribute: str = ""


@dataclass(frozen=True)
class MaterialProps:
    """What the engine needs from one material slot.

    - `albedo`: linear RGB diffuse albedo in [0, 1] (with a `source`: at a mid-grey source,
      for summaries; the bake samples the source).
    - `emission`: linear RGB emitted radiance (>= 0).
    - `warnings`: messages for the user (fallbacks, ignored features), naming the material.
    - `source`: `ColorSource` or None (constant albedo).
    """

    albedo: tuple[float, float, float]
    emission: tuple[float, float, float]
    warnings: tuple[str, ...] = ()
    source: ColorSource | None = None


class _Affine:
    """gain * source + bias, RGB, over at most one color source (a node's identity)."""

    def __init__(self, bias, gain=None, source=None):
        self.bias = np.asarray(bias, np.float64).reshape(3)
        self.gain = np.zeros(3) if gain is None else np.asarray(gain, np.float64).reshape(3)
        self.source = source  # (key, ColorSource without gain/bias) or None

    @property
    def constant(self) -> bool:
        return self.source is None or not np.any(self.gain)

    def scaled(self, k) -> _Affine:
        k = np.asarray(k, np.float64)
        return _Affine(self.bias * k, self.gain * k, self.source)

    def plus(self, other: _Affine) -> _Affine:
        if (self.source is not None and other.source is not None
                and self.source[0] != other.source[0] and np.any(self.gain)
                and np.any(other.gain)):
            raise _Unsupported("it mixes two different textures or color attributes")
        source = self.source if self.source is not None and np.any(self.gain) else other.source
        return _Affine(self.bias + other.bias, self.gain + other.gain, source)

    def times(self, other: _Affine) -> _Affine:
        if self.constant:
            return other.scaled(self.bias)
        if other.constant:
            return self.scaled(other.bias)
        raise _Unsupported("it multiplies a texture by a texture")


class _Unsupported(Exception):
    """The node tree has something we cannot read as constants; the message says what."""


def _f0(ior: float) -> float:
    return ((ior - 1.0) / (ior + 1.0)) ** 2 if ior > 0 else 0.0


def specular_factor(roughness: float, ior: float, specular_ior_level: float = 0.5) -> float:
    """Fraction of the base color that reaches the COLOR pass under the specular layer.

    Specular IOR Level l rescales F0 by 2*l (0.5 = the IOR's own F0); we turn that into an
    effective IOR and interpolate the measured table (bilinear in roughness and IOR).
    """
    f0 = min(max(_f0(ior) * 2.0 * max(specular_ior_level, 0.0), 0.0), 0.999)
    if f0 <= 0.0:
        return 1.0
    rough = np.asarray(PRINCIPLED_TABLE_ROUGHNESS, np.float64)
    iors = np.asarray(PRINCIPLED_TABLE_IOR, np.float64)
    table = np.asarray(PRINCIPLED_TABLE_FACTOR, np.float64)  # (roughness, ior)
    r = float(np.clip(roughness, rough[0], rough[-1]))
    per_ior = np.array([np.interp(r, rough, table[:, j]) for j in range(iors.size)])
    s = np.sqrt(f0)
    eff_ior = (1.0 + s) / (1.0 - s)
    if eff_ior > iors[-1]:
        # Past the table the specular albedo grows about as F0 does (exact at roughness 0).
        return float(max(0.0, 1.0 - (1.0 - per_ior[-1]) * f0 / _f0(iors[-1])))
    return float(np.interp(eff_ior, iors, per_ior))


def _rgb(value) -> np.ndarray:
    v = np.asarray(tuple(value), np.float64).reshape(-1)
    if v.size == 1:
        return np.repeat(v, 3)
    return v[:3]


def _input(node, name: str, required_unlinked: bool = True):
    sock = node.inputs.get(name)
    if sock is None:
        return None
    if required_unlinked and sock.is_linked:
        # Linked from a node group's input that is itself a constant: that constant.
        src, out = _linked_from(sock)
        if src is None and out is not None:
            return out.default_value
        raise _Unsupported(f"input '{name}' of node '{node.name}' is linked")
    return sock.default_value


class _Socket:
    """A socket seen from inside nested node groups: `stack` holds the group nodes that lead
    to it, so a Group Input node maps back to the right group node's inputs."""

    def __init__(self, socket, stack: tuple):
        self._socket, self.stack = socket, stack

    def __getattr__(self, name):
        return getattr(self._socket, name)


class _Inputs:
    def __init__(self, inputs, stack: tuple):
        self._inputs, self._stack = inputs, stack

    def __getitem__(self, key):
        return _Socket(self._inputs[key], self._stack)

    def get(self, key):
        socket = self._inputs.get(key)
        return None if socket is None else _Socket(socket, self._stack)

    def __iter__(self):
        return (_Socket(s, self._stack) for s in self._inputs)

    def __len__(self):
        return len(self._inputs)


class _Node:
    """A node inside nested node groups (see `_Socket`); everything else as the node."""

    def __init__(self, node, stack: tuple):
        self._node, self.stack = node, stack

    def __getattr__(self, name):
        return getattr(self._node, name)

    @property
    def inputs(self) -> _Inputs:
        return _Inputs(self._node.inputs, self.stack)


def _live_links(socket) -> list:
    return [lk for lk in socket.links if not getattr(lk, "is_muted", False)]


def _linked_from(socket):
    """The (node, output socket) feeding `socket`, skipping reroutes and muted links and
    looking through node groups (into a group's output, out of a Group Input node to the group
    node's input). (None, None) when nothing feeds it; (None, socket) when it comes from a
    group socket that is not linked: that socket's default value is the value."""
    stack = getattr(socket, "stack", ())
    raw = getattr(socket, "_socket", socket)
    crossed = False  # through a group boundary: an unlinked socket there holds the value
    for _ in range(1024):
        links = _live_links(raw)
        if not links:
            return None, (_Socket(raw, stack) if crossed else None)
        node, out = links[0].from_node, links[0].from_socket
        if node.bl_idname == "NodeReroute":
            raw = node.inputs[0]
            continue
        if node.bl_idname == "NodeGroupInput":
            if not stack:
                raise _Unsupported(f"Group Input node '{node.name}' outside a group")
            outer = next((s for s in stack[-1].inputs if s.identifier == out.identifier), None)
            if outer is None:
                raise _Unsupported(f"group input '{out.name}' has no socket on the group node")
            raw, stack, crossed = outer, stack[:-1], True
            continue
        if node.bl_idname == "ShaderNodeGroup":
            tree = node.node_tree
            output = None if tree is None else next(
                (n for n in tree.nodes if n.bl_idname == "NodeGroupOutput"
                 and getattr(n, "is_active_output", True)), None)
            if output is None:
                raise _Unsupported(f"node group '{node.name}' has no Group Output")
            inner = next((s for s in output.inputs if s.identifier == out.identifier), None)
            if inner is None:
                raise _Unsupported(f"node group '{node.name}' has no output '{out.name}'")
            raw, stack, crossed = inner, stack + (node,), True
            continue
        return (_Node(node, stack) if stack else node), (_Socket(out, stack) if stack else out)
    raise _Unsupported("the node graph loops")


def _image_source(node) -> tuple:
    """(key, ColorSource) of an Image Texture node's Color output."""
    image = node.image
    if image is None:
        raise _Unsupported(f"Image Texture node '{node.name}' has no image")
    if node.projection != "FLAT":
        raise _Unsupported(f"Image Texture node '{node.name}' uses {node.projection} "
                           f"projection (only Flat is read)")
    vector = node.inputs.get("Vector")
    uv_map = ""
    if vector is not None and vector.is_linked:
        src, out = _linked_from(vector)
        if src is None:
            pass
        elif src.bl_idname == "ShaderNodeUVMap":
            uv_map = src.uv_map
        elif src.bl_idname == "ShaderNodeTexCoord" and out.name == "UV":
            uv_map = ""
        else:
            raise _Unsupported(f"the Vector input of Image Texture node '{node.name}' comes "
                               f"from '{src.name}' (only UV Map and Texture Coordinate UV are "
                               f"read)")
    interpolation = node.interpolation if node.interpolation in (
        "Closest", "Linear", "Cubic", "Smart") else "Linear"
    source = ColorSource("IMAGE", (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), image=image,
                         interpolation=interpolation, extension=node.extension, uv_map=uv_map)
    key = ("IMAGE", image.name_full, interpolation, node.extension, uv_map)
    return key, source


def _color_node(node, out, depth: int) -> _Affine:
    """The color a node's output gives, as an affine form over one source."""
    if depth > 64:
        raise _Unsupported("the color graph is too deep")
    if getattr(node, "mute", False):
        raise _Unsupported(f"node '{node.name}' is muted")
    kind = node.bl_idname
    if kind == "ShaderNodeTexImage" and out.name == "Color":
        return _Affine(np.zeros(3), np.ones(3), _image_source(node))
    if kind == "ShaderNodeVertexColor" and out.name == "Color":
        name = node.layer_name
        source = ColorSource("ATTRIBUTE", (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), attribute=name)
        return _Affine(np.zeros(3), np.ones(3), (("ATTRIBUTE", name), source))
    if kind == "ShaderNodeAttribute" and out.name == "Color":
        if node.attribute_type != "GEOMETRY":
            raise _Unsupported(f"Attribute node '{node.name}' reads a {node.attribute_type} "
                               f"attribute (only Geometry attributes are read)")
        name = node.attribute_name
        source = ColorSource("ATTRIBUTE", (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), attribute=name)
        return _Affine(np.zeros(3), np.ones(3), (("ATTRIBUTE", name), source))
    if kind == "ShaderNodeRGB":
        return _Affine(_rgb(out.default_value))
    if kind in ("ShaderNodeMix", "ShaderNodeMixRGB"):
        if kind == "ShaderNodeMix":
            if node.data_type != "RGBA":
                raise _Unsupported(f"Mix node '{node.name}' does not mix colors")
            by_id = {sock.identifier: sock for sock in node.inputs}
            fac_socket = by_id["Factor_Float"]
            a_socket, b_socket = by_id["A_Color"], by_id["B_Color"]
            clamp_factor = node.clamp_factor
        else:
            fac_socket, a_socket, b_socket = node.inputs["Fac"], node.inputs[1], node.inputs[2]
            clamp_factor = True
        if fac_socket is None or fac_socket.is_linked:
            raise _Unsupported(f"the factor of Mix node '{node.name}' is not a constant")
        fac = float(fac_socket.default_value)
        if clamp_factor:
            fac = min(max(fac, 0.0), 1.0)
        a = _color_socket(a_socket, depth + 1)
        b = _color_socket(b_socket, depth + 1)
        blend = node.blend_type
        if blend == "MIX":
            return a.scaled(1.0 - fac).plus(b.scaled(fac))
        if blend == "MULTIPLY":
            return a.scaled(1.0 - fac).plus(a.times(b).scaled(fac))
        if blend == "ADD":
            return a.plus(b.scaled(fac))
        raise _Unsupported(f"Mix node '{node.name}' uses blend mode {blend} (Mix, Multiply "
                           f"and Add are read)")
    raise _Unsupported(f"node '{node.name}' ({node.bl_label}) is not read as a color")


def _color_socket(socket, depth: int = 0) -> _Affine:
    """The color reaching input `socket`: its default value when unlinked (or the default of
    the group socket it comes from)."""
    if not socket.is_linked:
        return _Affine(_rgb(socket.default_value))
    node, out = _linked_from(socket)
    if node is None:
        return _Affine(_rgb((out if out is not None else socket).default_value))
    return _color_node(node, out, depth)


def _color_input(node, name: str, notes: list[str]) -> _Affine:
    """The color of input `name` of a BSDF; what we cannot follow falls back to the socket's
    default value, with a note."""
    socket = node.inputs[name]
    try:
        return _color_socket(socket)
    except _Unsupported as why:
        value = _rgb(socket.default_value)
        notes.append(f"the '{name}' input of '{node.name}' is not understood ({why}); using its "
                     f"default value ({', '.join(f'{c:.3g}' for c in value)})")
        return _Affine(value)


def _principled(node, notes: list[str]) -> tuple[_Affine, np.ndarray]:
    base = _color_input(node, "Base Color", notes)
    metallic = float(_input(node, "Metallic"))
    roughness = float(_input(node, "Roughness"))
    ior = float(_input(node, "IOR"))
    level_value = _input(node, "Specular IOR Level")
    level = 0.5 if level_value is None else float(level_value)
    transmission = float(_input(node, "Transmission Weight") or 0.0)
    emission = _rgb(_input(node, "Emission Color")) * float(_input(node, "Emission Strength"))
    for name in ("Coat Weight", "Sheen Weight"):
        value = _input(node, name, required_unlinked=False)
        if value is not None and float(value) > 0:
            notes.append(f"'{name}' is ignored")
    alpha = _input(node, "Alpha", required_unlinked=False)
    if alpha is not None and float(alpha) < 1:
        notes.append("transparency (Alpha < 1) is ignored")
    factor = specular_factor(roughness, ior, level)
    albedo = base.scaled((1.0 - metallic) * (1.0 - transmission) * factor)
    return albedo, emission


NO_DIFFUSE_SHADERS = frozenset((
    "ShaderNodeBsdfGlass", "ShaderNodeBsdfGlossy", "ShaderNodeBsdfAnisotropic",
    "ShaderNodeBsdfRefraction", "ShaderNodeBsdfTransparent", "ShaderNodeHoldout",
    "ShaderNodeBsdfHair", "ShaderNodeBsdfHairPrincipled", "ShaderNodeBsdfMetallic",
))
"""Closures without a diffuse component: no albedo and no emission of their own."""


def _shader(node, notes: list[str], depth: int = 0) -> tuple[_Affine, np.ndarray]:
    """(albedo as an affine form, emission) of the closure made by `node`."""
    if depth > 64:
        raise _Unsupported("the shader graph is too deep")
    if node is None:
        return _Affine(np.zeros(3)), np.zeros(3)
    if getattr(node, "mute", False):
        raise _Unsupported(f"node '{node.name}' is muted")
    kind = node.bl_idname
    if kind == "ShaderNodeBsdfPrincipled":
        return _principled(node, notes)
    if kind == "ShaderNodeBsdfDiffuse":
        return _color_input(node, "Color", notes), np.zeros(3)
    if kind == "ShaderNodeEmission":
        strength = float(_input(node, "Strength"))
        return _Affine(np.zeros(3)), _rgb(_input(node, "Color")) * strength
    if kind in NO_DIFFUSE_SHADERS:  # no diffuse part: Cycles' Diffuse bake reads 0 there
        return _Affine(np.zeros(3)), np.zeros(3)
    if kind == "ShaderNodeAddShader":
        a = _shader(_linked_from(node.inputs[0])[0], notes, depth + 1)
        b = _shader(_linked_from(node.inputs[1])[0], notes, depth + 1)
        return a[0].plus(b[0]), a[1] + b[1]
    if kind == "ShaderNodeMixShader":
        fac = float(np.clip(_input(node, "Fac"), 0.0, 1.0))
        a = _shader(_linked_from(node.inputs[1])[0], notes, depth + 1)
        b = _shader(_linked_from(node.inputs[2])[0], notes, depth + 1)
        return (a[0].scaled(1 - fac).plus(b[0].scaled(fac)),
                (1 - fac) * a[1] + fac * b[1])
    raise _Unsupported(f"node '{node.name}' ({node.bl_label}) is not supported")


def _viewport(material) -> np.ndarray:
    return _rgb(tuple(material.diffuse_color)[:3])


def material_props(material) -> MaterialProps:
    """Albedo and emission of `material` (a `bpy.types.Material` or None)."""
    if material is None:
        return MaterialProps(DEFAULT_ALBEDO, (0.0, 0.0, 0.0))
    name = material.name
    tree = material.node_tree
    notes: list[str] = []
    try:
        if tree is None:
            raise _Unsupported("it has no shader nodes")
        output = tree.get_output_node("CYCLES")
        if output is None:
            raise _Unsupported("it has no active Material Output node")
        surface = output.inputs.get("Surface")
        node, _ = _linked_from(surface)
        if node is None:
            return MaterialProps((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # Cycles: black surface
        affine, emission = _shader(node, notes)
    except _Unsupported as why:
        albedo = np.clip(_viewport(material), 0.0, 1.0)
        msg = (f"Material '{name}': {why}; using its viewport color "
               f"({', '.join(f'{c:.3g}' for c in albedo)}) as diffuse albedo and no emission")
        return MaterialProps(tuple(float(c) for c in albedo), (0.0, 0.0, 0.0), (msg,))
    warnings = tuple(f"Material '{name}': {note}" for note in notes)
    source = None
    if affine.constant:
        albedo = affine.bias
        if np.any(albedo > 1.0):
            warnings += (f"Material '{name}': diffuse albedo above 1 clamped to 1",)
    else:
        albedo = affine.gain * 0.5 + affine.bias
        src = affine.source[1]
        source = ColorSource(src.kind, tuple(float(c) for c in affine.gain),
                             tuple(float(c) for c in affine.bias), image=src.image,
                             interpolation=src.interpolation, extension=src.extension,
                             uv_map=src.uv_map, attribute=src.attribute)
    if not np.all(np.isfinite(albedo)):
        warnings += (f"Material '{name}': its color is NaN or infinite; baked as black (set "
                     f"the color to finite values)",)
        albedo, source = np.zeros(3), None
    if not np.all(np.isfinite(emission)):
        warnings += (f"Material '{name}': its emission color or strength is NaN or infinite; "
                     f"baked without emission (set them to finite values)",)
        emission = np.zeros(3)
    albedo = np.clip(albedo, 0.0, 1.0)
    emission = np.maximum(emission, 0.0)
    if above_max_emission(emission):
        warnings += (f"Material '{name}': its emission ({float(np.max(emission)):.3g}) is "
                     f"above the {MAX_EMISSION:g} pbgi's 32-bit arithmetic holds; baked at "
                     f"{MAX_EMISSION:g} (lower the Emission Strength and raise the exposure "
                     f"instead)",)
        emission = emission * (MAX_EMISSION / float(np.max(emission)))
    return MaterialProps(tuple(float(c) for c in albedo), tuple(float(c) for c in emission),
                         warnings, source)
