"""Diffuse albedo and emitted radiance of a Blender material, read from its node tree.

The engine needs, per material, the albedo that Cycles' Diffuse COLOR pass would show and the
emitted radiance (strength * color). We read constant inputs of Principled BSDF, Diffuse BSDF and
Emission nodes, combined through Add and Mix Shader (constant factor) and Reroute nodes. Anything
else (textures, groups, other BSDFs, a linked input that matters) falls back to the material's
viewport color (`Material.diffuse_color`) with a warning naming the material, so a bake never
silently uses a made-up color.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
class MaterialProps:
    """What the engine needs from one material slot.

    - `albedo`: linear RGB diffuse albedo in [0, 1].
    - `emission`: linear RGB emitted radiance (>= 0).
    - `warnings`: messages for the user (fallbacks, ignored features), naming the material.
    """

    albedo: tuple[float, float, float]
    emission: tuple[float, float, float]
    warnings: tuple[str, ...] = ()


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
        raise _Unsupported(f"input '{name}' of node '{node.name}' is linked")
    return sock.default_value


def _linked_from(socket):
    """The (node, output socket) feeding `socket`, skipping reroutes and muted links."""
    links = [lk for lk in socket.links if not getattr(lk, "is_muted", False)]
    if not links:
        return None, None
    link = links[0]
    node, out = link.from_node, link.from_socket
    seen = 0
    while node.bl_idname == "NodeReroute" and seen < 256:
        seen += 1
        inner = [lk for lk in node.inputs[0].links if not getattr(lk, "is_muted", False)]
        if not inner:
            return None, None
        node, out = inner[0].from_node, inner[0].from_socket
    return node, out


def _principled(node, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    base = _rgb(_input(node, "Base Color"))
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
    albedo = base * (1.0 - metallic) * (1.0 - transmission) * factor
    return albedo, emission


def _shader(node, notes: list[str], depth: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(albedo, emission) of the closure made by `node`."""
    if depth > 64:
        raise _Unsupported("the shader graph is too deep")
    if node is None:
        return np.zeros(3), np.zeros(3)
    if getattr(node, "mute", False):
        raise _Unsupported(f"node '{node.name}' is muted")
    kind = node.bl_idname
    if kind == "ShaderNodeBsdfPrincipled":
        return _principled(node, notes)
    if kind == "ShaderNodeBsdfDiffuse":
        return _rgb(_input(node, "Color")), np.zeros(3)
    if kind == "ShaderNodeEmission":
        strength = float(_input(node, "Strength"))
        return np.zeros(3), _rgb(_input(node, "Color")) * strength
    if kind == "ShaderNodeAddShader":
        a = _shader(_linked_from(node.inputs[0])[0], notes, depth + 1)
        b = _shader(_linked_from(node.inputs[1])[0], notes, depth + 1)
        return a[0] + b[0], a[1] + b[1]
    if kind == "ShaderNodeMixShader":
        fac = float(np.clip(_input(node, "Fac"), 0.0, 1.0))
        a = _shader(_linked_from(node.inputs[1])[0], notes, depth + 1)
        b = _shader(_linked_from(node.inputs[2])[0], notes, depth + 1)
        return (1 - fac) * a[0] + fac * b[0], (1 - fac) * a[1] + fac * b[1]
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
        albedo, emission = _shader(node, notes)
    except _Unsupported as why:
        albedo = np.clip(_viewport(material), 0.0, 1.0)
        msg = (f"Material '{name}': {why}; using its viewport color "
               f"({', '.join(f'{c:.3g}' for c in albedo)}) as diffuse albedo and no emission")
        return MaterialProps(tuple(float(c) for c in albedo), (0.0, 0.0, 0.0), (msg,))
    warnings = tuple(f"Material '{name}': {note}" for note in notes)
    if np.any(albedo > 1.0):
        warnings += (f"Material '{name}': diffuse albedo above 1 clamped to 1",)
    albedo = np.clip(albedo, 0.0, 1.0)
    emission = np.maximum(emission, 0.0)
    return MaterialProps(tuple(float(c) for c in albedo), tuple(float(c) for c in emission),
                         warnings)
