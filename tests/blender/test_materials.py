"""Diffuse albedo and emission read from material node trees (Cycles' COLOR pass numbers)."""

from __future__ import annotations

from pathlib import Path

import bpy  # noqa: I001
import numpy as np
import pytest

from addon.blender import materials
from addon.blender.extract import extract_scene
from addon.blender.materials import material_props


def _principled(name="Mat", **inputs):
    mat = bpy.data.materials.new(name)
    node = mat.node_tree.nodes["Principled BSDF"]
    for key, value in inputs.items():
        sock = node.inputs[key]
        sock.default_value = (value, value, value, 1.0) if key.endswith("Color") else value
    return mat


def _tree(name, build):
    """Material whose output is fed by `build(nodes, links)` -> the shader output socket."""
    mat = bpy.data.materials.new(name)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    links.new(build(nodes, links), out.inputs["Surface"])
    return mat


def _diffuse(nodes, color):
    node = nodes.new("ShaderNodeBsdfDiffuse")
    node.inputs["Color"].default_value = (*color, 1.0)
    return node


def _emission(nodes, color, strength):
    node = nodes.new("ShaderNodeEmission")
    node.inputs["Color"].default_value = (*color, 1.0)
    node.inputs["Strength"].default_value = strength
    return node


def test_principled_default_specular_layer(fresh_scene):
    props = material_props(_principled(**{"Base Color": 0.6}))
    assert props.albedo == pytest.approx((0.5776,) * 3, abs=1e-3)
    assert props.emission == (0.0, 0.0, 0.0)
    assert props.warnings == ()


@pytest.mark.parametrize("key", ["Metallic", "Transmission Weight"])
def test_principled_metallic_and_transmission(fresh_scene, key):
    props = material_props(_principled(**{"Base Color": 0.6, key: 0.5}))
    assert props.albedo == pytest.approx((0.2888,) * 3, abs=1e-3)


def test_principled_colored_base_and_no_specular(fresh_scene):
    mat = _principled(**{"Specular IOR Level": 0.0})
    mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.9, 0.3, 0.1, 1)
    # Without a specular layer the diffuse layer gets the whole base color.
    assert material_props(mat).albedo == pytest.approx((0.9, 0.3, 0.1), abs=1e-6)


def test_specular_factor_shape():
    assert materials.specular_factor(0.5, 1.5, 0.5) == pytest.approx(0.9627, abs=2e-3)
    assert materials.specular_factor(0.5, 1.5, 0.0) == 1.0
    assert materials.specular_factor(0.5, 1.0, 0.5) == pytest.approx(1.0)
    # A denser dielectric reflects more, so less reaches the diffuse layer.
    assert materials.specular_factor(0.5, 2.0, 0.5) < materials.specular_factor(0.5, 1.33, 0.5)


REFERENCE = Path(__file__).resolve().parents[1] / "reference" / "data" / "principled_color.npz"


def test_principled_table_matches_cycles(fresh_scene):
    """Base color 0.6 over Cycles' measured roughness x IOR grid, and the three reference
    planes (default, metallic 0.5, transmission 0.5)."""
    if not REFERENCE.is_file():
        pytest.skip(f"{REFERENCE} not rendered yet")
    with np.load(REFERENCE) as ref:
        ratio = 0.5 * (ref["table/ratio_a"] + ref["table/ratio_b"])
        assert ratio.shape[:2] == (ref["table/roughness"].size, ref["table/ior"].size)
        for i, rough in enumerate(ref["table/roughness"].tolist()):
            for j, ior in enumerate(ref["table/ior"].tolist()):
                mat = _principled(**{"Base Color": 0.6, "Roughness": rough, "IOR": ior})
                assert material_props(mat).albedo == pytest.approx(0.6 * ratio[i, j], abs=2e-4)
        cases = {"Default": {}, "Metallic": {"Metallic": 0.5},
                 "Transmission": {"Transmission Weight": 0.5}}
        for name, inputs in cases.items():
            baked = 0.5 * (ref[f"{name}/a"] + ref[f"{name}/b"])
            weight = ref[f"{name}/A"]
            expected = (baked * weight[:, None]).sum(0) / weight.sum()
            mat = _principled(name, **{"Base Color": 0.6, **inputs})
            assert material_props(mat).albedo == pytest.approx(expected, abs=2e-4)


def test_principled_between_table_points(fresh_scene):
    low = materials.specular_factor(0.25, 1.5)
    high = materials.specular_factor(0.375, 1.5)
    assert min(low, high) < materials.specular_factor(0.3, 1.5) < max(low, high)
    # Specular IOR Level 1 doubles F0 = 0.04 -> 0.08: like IOR 1.79.
    assert materials.specular_factor(0.5, 1.5, 1.0) == pytest.approx(
        materials.specular_factor(0.5, 1.789, 0.5), abs=1e-3)
    # Past the table (IOR 3 with level 1: F0 0.5) it keeps falling, but stays >= 0.
    assert 0.0 <= materials.specular_factor(0.0, 3.0, 1.0) < materials.specular_factor(0.0, 3.0)
    assert materials.specular_factor(0.0, 3.0, 1.0) == pytest.approx(0.5, abs=1e-3)


def test_principled_emission(fresh_scene):
    mat = _principled(**{"Emission Strength": 2.5})
    mat.node_tree.nodes["Principled BSDF"].inputs["Emission Color"].default_value = (1, .5, .2, 1)
    assert material_props(mat).emission == pytest.approx((2.5, 1.25, 0.5))


def test_diffuse_bsdf(fresh_scene):
    mat = _tree("Diffuse", lambda nodes, links: _diffuse(nodes, (0.2, 0.4, 0.6)).outputs[0])
    props = material_props(mat)
    assert props.albedo == pytest.approx((0.2, 0.4, 0.6))
    assert props.emission == (0.0, 0.0, 0.0)


def test_emission_node(fresh_scene):
    mat = _tree("Lamp", lambda nodes, links: _emission(nodes, (1.0, 0.5, 0.25), 3.0).outputs[0])
    props = material_props(mat)
    assert props.albedo == (0.0, 0.0, 0.0)
    assert props.emission == pytest.approx((3.0, 1.5, 0.75))


def test_add_and_mix_shaders(fresh_scene):
    def add(nodes, links):
        node = nodes.new("ShaderNodeAddShader")
        links.new(_diffuse(nodes, (0.5, 0.5, 0.5)).outputs[0], node.inputs[0])
        links.new(_emission(nodes, (1.0, 1.0, 1.0), 2.0).outputs[0], node.inputs[1])
        return node.outputs[0]

    props = material_props(_tree("Add", add))
    assert props.albedo == pytest.approx((0.5,) * 3)
    assert props.emission == pytest.approx((2.0,) * 3)

    def mix(nodes, links):
        node = nodes.new("ShaderNodeMixShader")
        node.inputs["Fac"].default_value = 0.25
        links.new(_diffuse(nodes, (0.8, 0.8, 0.8)).outputs[0], node.inputs[1])
        reroute = nodes.new("NodeReroute")
        links.new(_emission(nodes, (1.0, 0.0, 0.0), 4.0).outputs[0], reroute.inputs[0])
        links.new(reroute.outputs[0], node.inputs[2])
        return node.outputs[0]

    props = material_props(_tree("Mix", mix))
    assert props.albedo == pytest.approx((0.6,) * 3)
    assert props.emission == pytest.approx((1.0, 0.0, 0.0))


def test_unreadable_color_input_falls_back_to_its_default_value(fresh_scene):
    mat = _principled("Textured")
    mat.diffuse_color = (0.1, 0.2, 0.3, 1.0)
    tex = mat.node_tree.nodes.new("ShaderNodeTexNoise")
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.5, 0.25, 1.0, 1.0)
    mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    props = material_props(mat)
    factor = materials.SPECULAR_FACTOR_DEFAULT
    assert props.albedo == pytest.approx((0.5 * factor, 0.25 * factor, factor), abs=1e-4)
    assert props.source is None
    assert len(props.warnings) == 1 and "'Textured'" in props.warnings[0]
    assert "Base Color" in props.warnings[0] and "default value" in props.warnings[0]


def test_unsupported_shader_falls_back(fresh_scene):
    mat = _tree("Shiny", lambda nodes, links: nodes.new("ShaderNodeBsdfGlossy").outputs[0])
    mat.diffuse_color = (0.5, 0.25, 0.125, 1.0)
    props = material_props(mat)
    assert props.albedo == pytest.approx((0.5, 0.25, 0.125))
    assert "'Shiny'" in props.warnings[0]


def test_no_material_is_grey(fresh_scene):
    assert material_props(None).albedo == pytest.approx((0.8, 0.8, 0.8))


def test_material_slots_reach_the_scene(fresh_scene):
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.object
    red = bpy.data.materials.new("Red")
    red.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (1, 0, 0, 1)
    blue = _tree("Blue", lambda nodes, links: _diffuse(nodes, (0.0, 0.0, 1.0)).outputs[0])
    cube.data.materials.append(red)
    cube.data.materials.append(blue)
    mesh = cube.data
    mesh.polygons[0].material_index = 1
    ex = extract_scene(fresh_scene, bpy.context.evaluated_depsgraph_get())
    albedo = ex.scene.material_albedo[ex.scene.triangle_material]
    blue_rows = np.all(np.isclose(albedo, (0.0, 0.0, 1.0)), axis=1)
    assert blue_rows.sum() == 2  # one quad face = two triangles
    assert np.allclose(albedo[~blue_rows], (0.9627, 0.0, 0.0), atol=2e-3)
    target = ex.targets[0]
    assert np.isclose(target.corner_albedo[:, 2], 1.0).sum() == 4  # that face's corners
