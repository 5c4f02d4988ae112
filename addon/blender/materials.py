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
# gives 0.5776, i.e. factor 0.9627.
SPECULAR_FACTOR_DEFAULT = 0.9627
F0_DEFAULT_IOR = 0.04  # ((1.5 - 1) / (1.5 + 1))^2

# Factor table over roughness x IOR, measured with Cycles' COLOR pass
# (tests/reference/data/principled_color.npz, `table/ratio_a` and `table/ratio_b` averaged over
# the color channels). None while that reference has not been rendered; then
# `specular_factor()` scales the default's specular albedo by F0 (first order, ignores roughness).
PRINCIPLED_TABLE_ROUGHNESS: tuple[float, ...] | None = None
PRINCIPLED_TABLE_IOR: tuple[float, ...] | None = None
PRINCIPLED_TABLE_FACTOR: tuple[tuple[float, ...], ...] | None = None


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
    effective IOR and look it up in the measured table, or use the first-order model.
    """
    f0 = min(max(_f0(ior) * 2.0 * max(specular_ior_level, 0.0), 0.0), 0.999)
    if f0 <= 0.0:
        return 1.0
    if PRINCIPLED_TABLE_FACTOR is None:
        return float(min(1.0, max(0.0, 1.0 - (1.0 - SPECULAR_FACTOR_DEFAULT) * f0
                                  / F0_DEFAULT_IOR)))
    s = np.sqrt(f0)
    eff_ior = (1.0 + s) / (1.0 - s)
    rough = np.asarray(PRINCIPLED_TABLE_ROUGHNESS, np.float64)
    iors = np.asarray(PRINCIPLED_TABLE_IOR, np.float64)
    table = np.asarray(PRINCIPLED_TABLE_FACTOR, np.float64)  # (roughness, ior)
    r = float(np.clip(roughness, rough[0], rough[-1]))
    per_ior = np.array([np.interp(r, rough, table[:, j]) for j in range(iors.size)])
    if eff_ior < iors[0]:
        # Below the table, go linearly in F0 to factor 1 at F0 = 0 (no specular layer).
        return float(1.0 - (1.0 - per_ior[0]) * f0 / _f0(iors[0]))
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
