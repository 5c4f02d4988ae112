"""Diffuse albedo and emission read from material node trees (Cycles' COLOR pass numbers)."""

from __future__ import annotations

from pathlib import Path

import bpy  # noqa: I001
import numpy as np
import pytest

from addon.blender import image_read, materials
from addon.blender.extract import extract_scene
from addon.blender.materials import material_props
from readback import attribute_rgba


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
    mat = _tree("Shiny", lambda nodes, links: nodes.new("ShaderNodeBsdfToon").outputs[0])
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


# ---------------------------------------------------------------------------------------------
# Textured albedo (issue 3): the color source of a BSDF, as gain * source + bias


def _image(name="Tex", rgb=((0.5, 0.25, 1.0),), colorspace="sRGB", float_buffer=False):
    """A packed 2 x 1 (or n x 1) image of the given colors (stored values)."""
    image = bpy.data.images.new(name, len(rgb), 1, float_buffer=float_buffer)
    image.colorspace_settings.name = colorspace
    rgba = np.ones((1, len(rgb), 4), np.float32)
    rgba[0, :, :3] = rgb
    image.pixels.foreach_set(rgba.ravel())
    image.update()
    return image


def _textured(name, build_color, shader="ShaderNodeBsdfDiffuse", socket="Color"):
    def build(nodes, links):
        bsdf = nodes.new(shader)
        links.new(build_color(nodes, links), bsdf.inputs[socket])
        return bsdf.outputs[0]
    return _tree(name, build)


def _tex_node(nodes, image, interpolation="Linear"):
    node = nodes.new("ShaderNodeTexImage")
    node.image = image
    node.interpolation = interpolation
    return node


def test_image_texture_is_the_albedo_source(fresh_scene):
    image = _image()
    props = material_props(_textured("Img", lambda n, lk: _tex_node(n, image, "Closest")
                                     .outputs["Color"]))
    assert props.warnings == ()
    src = props.source
    assert src.kind == "IMAGE" and src.image == image and src.interpolation == "Closest"
    assert src.gain == pytest.approx((1, 1, 1)) and src.bias == pytest.approx((0, 0, 0))
    assert src.uv_map == ""


def test_principled_base_color_texture_carries_the_specular_factor(fresh_scene):
    image = _image()
    props = material_props(_textured("P", lambda n, lk: _tex_node(n, image).outputs["Color"],
                                     "ShaderNodeBsdfPrincipled", "Base Color"))
    assert props.source.gain == pytest.approx((materials.SPECULAR_FACTOR_DEFAULT,) * 3, abs=1e-4)


@pytest.mark.parametrize("node_type", ["ShaderNodeMix", "ShaderNodeMixRGB"])
def test_mix_and_multiply_with_constants_are_affine(fresh_scene, node_type):
    image = _image()

    def mix(blend, fac, other):
        def build(nodes, links):
            node = nodes.new(node_type)
            if node_type == "ShaderNodeMix":
                node.data_type = "RGBA"
                sockets = {s.identifier: s for s in node.inputs}
                fac_s, a_s, b_s = sockets["Factor_Float"], sockets["A_Color"], sockets["B_Color"]
            else:
                fac_s, a_s, b_s = node.inputs["Fac"], node.inputs[1], node.inputs[2]
            node.blend_type = blend
            fac_s.default_value = fac
            b_s.default_value = (*other, 1.0)
            links.new(_tex_node(nodes, image).outputs["Color"], a_s)
            return node.outputs[2] if node_type == "ShaderNodeMix" else node.outputs[0]
        return build

    multiply = material_props(_textured("Mul", mix("MULTIPLY", 1.0, (0.5, 0.25, 1.0))))
    assert multiply.source.gain == pytest.approx((0.5, 0.25, 1.0))
    assert multiply.source.bias == pytest.approx((0, 0, 0))
    blend = material_props(_textured("Mix", mix("MIX", 0.25, (0.2, 0.4, 0.8))))
    assert blend.source.gain == pytest.approx((0.75,) * 3)
    assert blend.source.bias == pytest.approx((0.05, 0.1, 0.2))


def test_uv_map_node_and_color_attribute_node(fresh_scene):
    image = _image()

    def with_uv(nodes, links):
        tex = _tex_node(nodes, image)
        uv = nodes.new("ShaderNodeUVMap")
        uv.uv_map = "Lightmap"
        links.new(uv.outputs["UV"], tex.inputs["Vector"])
        return tex.outputs["Color"]

    assert material_props(_textured("UV", with_uv)).source.uv_map == "Lightmap"

    def attribute(nodes, links):
        node = nodes.new("ShaderNodeVertexColor")
        node.layer_name = "Paint"
        return node.outputs["Color"]

    src = material_props(_textured("Attr", attribute)).source
    assert src.kind == "ATTRIBUTE" and src.attribute == "Paint"


def test_unreadable_vector_input_falls_back_to_the_default_value(fresh_scene):
    image = _image()

    def mapped(nodes, links):
        tex = _tex_node(nodes, image)
        mapping = nodes.new("ShaderNodeMapping")
        links.new(mapping.outputs[0], tex.inputs["Vector"])
        return tex.outputs["Color"]

    mat = _textured("Mapped", mapped)
    mat.node_tree.nodes["Diffuse BSDF"].inputs["Color"].default_value = (0.3, 0.3, 0.3, 1.0)
    props = material_props(mat)
    assert props.source is None and props.albedo == pytest.approx((0.3,) * 3)
    assert len(props.warnings) == 1 and "'Mapped'" in props.warnings[0]
    assert "Mapping" in props.warnings[0] and "default value" in props.warnings[0]


def test_two_different_textures_fall_back_with_a_warning(fresh_scene):
    a, b = _image("A"), _image("B")

    def two(nodes, links):
        node = nodes.new("ShaderNodeMixRGB")
        node.inputs["Fac"].default_value = 0.5
        links.new(_tex_node(nodes, a).outputs["Color"], node.inputs[1])
        links.new(_tex_node(nodes, b).outputs["Color"], node.inputs[2])
        return node.outputs[0]

    props = material_props(_textured("Two", two))
    assert props.source is None and "two different textures" in props.warnings[0]


def test_image_pixels_decode_the_color_space(fresh_scene):
    srgb = image_read.image_pixels(_image("S", ((0.5, 0.5, 0.5),), "sRGB"))[0]
    raw = image_read.image_pixels(_image("N", ((0.5, 0.5, 0.5),), "Non-Color"))[0]
    flt = image_read.image_pixels(_image("F", ((0.5, 0.5, 0.5),), "Linear Rec.709",
                                        float_buffer=True))[0]
    assert srgb[0, 0, 0] == pytest.approx(0.2140, abs=2e-3)  # decoded (byte-quantized)
    assert raw[0, 0, 0] == pytest.approx(0.5, abs=3e-3)
    assert flt[0, 0, 0] == pytest.approx(0.5, abs=1e-6)
    missing = bpy.data.images.new("Missing", 4, 4)
    missing.source = "FILE"
    missing.filepath = "/nonexistent/missing.png"  # a file that went away
    missing.reload()
    pixels, warnings = image_read.image_pixels(missing)
    assert pixels is None and "no pixels" in warnings[0]


@pytest.mark.parametrize("saved", [False, True])
def test_big_images_are_read_scaled_without_a_full_size_copy(fresh_scene, monkeypatch,
                                                             tmp_path, saved):
    """Above MAX_TEXTURE_PIXELS an image is read smaller, the colors kept, the user's image
    and the file's images unchanged. Saved: from a copy Blender scales, with no float buffer
    of its full size (issue 14: a 16k texture peaked at 15.4 GB); unsaved edits (a copy
    would lose them): read whole, averaged down, and the message says to save it."""
    import tracemalloc

    from addon.core.textures import srgb_to_linear

    monkeypatch.setattr(image_read, "MAX_TEXTURE_PIXELS", 64 * 32)
    image = bpy.data.images.new("Big", 256, 128)  # a byte (sRGB) image, as PNGs load
    rgba = np.ones((128, 256, 4), np.float32)
    rgba[:, :128, :3] = (0.8, 0.2, 0.1)
    rgba[:, 128:, :3] = (0.1, 0.3, 0.9)
    image.pixels.foreach_set(rgba.ravel())
    image.update()
    if saved:
        image.filepath_raw = str(tmp_path / "big.png")
        image.file_format = "PNG"
        image.save()
    assert image.is_dirty != saved
    names = sorted(i.name for i in bpy.data.images)
    tracemalloc.start()
    try:
        pixels, warnings = image_read.image_pixels(image)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert pixels.shape == (32, 64, 3)
    if saved:
        assert peak < 256 * 128 * 4 * 4 / 2 and not warnings  # a full read alone is 512 KiB
    else:
        assert len(warnings) == 1 and "'Big'" in warnings[0] and "save the image" in warnings[0]
    stored = np.round(np.array([[0.8, 0.2, 0.1], [0.1, 0.3, 0.9]]) * 255) / 255
    want = srgb_to_linear(stored.astype(np.float32))
    np.testing.assert_allclose(pixels[:, :32].reshape(-1, 3).mean(axis=0), want[0], atol=4e-3)
    np.testing.assert_allclose(pixels[:, 32:].reshape(-1, 3).mean(axis=0), want[1], atol=4e-3)
    assert tuple(image.size) == (256, 128) and image.is_dirty != saved
    assert sorted(i.name for i in bpy.data.images) == names
    assert image_read.read_size(256, 128, 64 * 32) == (64, 32)
    assert image_read.read_size(100, 50, 10**6) == (100, 50)


def test_box_filter_averages_each_source_pixel_once():
    rng = np.random.default_rng(3)
    px = rng.random((7, 10, 4)).astype(np.float32)
    out = image_read.box_filter(px, 3, 2)
    rows, cols = (np.arange(7) * 2) // 7, (np.arange(10) * 3) // 10
    for y in range(2):
        for x in range(3):
            np.testing.assert_allclose(out[y, x], px[rows == y][:, cols == x].mean(axis=(0, 1)),
                                       rtol=1e-6)


def test_vertex_color_pass_samples_the_texture_at_each_corner(fresh_scene):
    """A 2 x 2 checker (Closest) on a plane whose corners sit at the cell centers: the COLOR
    pass at each corner is the decoded cell color (closed form)."""
    from addon.blender.bake_scene import bake_scene

    cells = ((0.9, 0.1, 0.1), (0.1, 0.9, 0.1), (0.1, 0.1, 0.9), (0.9, 0.9, 0.1))
    image = bpy.data.images.new("Cells", 2, 2)
    rgba = np.ones((2, 2, 4), np.float32)
    rgba[0, 0, :3], rgba[0, 1, :3], rgba[1, 0, :3], rgba[1, 1, :3] = cells
    image.pixels.foreach_set(rgba.ravel())
    image.update()
    mat = _textured("Cells", lambda n, lk: _tex_node(n, image, "Closest").outputs["Color"])
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.object
    obj.data.materials.append(mat)
    layer = obj.data.uv_layers.active
    uv = np.empty(len(obj.data.loops) * 2, np.float32)
    layer.data.foreach_get("uv", uv)
    layer.data.foreach_set("uv", 0.25 + 0.5 * uv)  # corners (0|1) -> cell centers (.25|.75)
    bake_scene(fresh_scene, bpy.context.evaluated_depsgraph_get(),
               {"use_pass_color": True, "use_pass_indirect": False, "use_pass_direct": False})
    got = attribute_rgba(obj.data.color_attributes["PBGI"])[:, :3]
    uv = uv.reshape(-1, 2)
    x, y = (uv[:, 0] > 0.5).astype(int), (uv[:, 1] > 0.5).astype(int)
    want = np.round(np.array(cells)[y * 2 + x] * 255) / 255  # a byte image stores 8 bits
    decoded = np.where(want <= 0.04045, want / 12.92, ((want + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(got, decoded, atol=3e-3)


def test_udim_tiles_are_read_as_their_first_tile_with_a_warning(fresh_scene):
    tiles = bpy.data.images.new("Tiles", 4, 4, tiled=True)
    assert tiles.source == "TILED"
    pixels, warnings = image_read.image_pixels(tiles)
    assert pixels is not None and pixels.shape == (4, 4, 3)
    assert any("UDIM" in w and "'Tiles'" in w for w in warnings)


def test_closures_without_a_diffuse_part_have_no_albedo(fresh_scene):
    """Glass, Glossy, Transparent...: Cycles' Diffuse bake reads 0 there; a Mix Shader of
    Emission and Glass keeps its emission (issue 14: baked 0 emission)."""
    for kind in ("ShaderNodeBsdfGlass", "ShaderNodeBsdfGlossy", "ShaderNodeBsdfTransparent"):
        props = material_props(_tree(kind, lambda nodes, links, k=kind: nodes.new(k).outputs[0]))
        assert props.albedo == (0.0, 0.0, 0.0) and props.emission == (0.0, 0.0, 0.0)
        assert not props.warnings

    def lamp_glass(nodes, links):
        node = nodes.new("ShaderNodeMixShader")
        node.inputs["Fac"].default_value = 0.5
        links.new(_emission(nodes, (1.0, 0.5, 0.25), 4.0).outputs[0], node.inputs[1])
        links.new(nodes.new("ShaderNodeBsdfGlass").outputs[0], node.inputs[2])
        return node.outputs[0]

    props = material_props(_tree("LampGlass", lamp_glass))
    assert props.emission == pytest.approx((2.0, 1.0, 0.5))
    assert props.albedo == (0.0, 0.0, 0.0) and not props.warnings


def test_attribute_node_reads_a_color_attribute(fresh_scene):
    def attribute(nodes, links):
        node = nodes.new("ShaderNodeAttribute")
        node.attribute_name = "Paint"
        return node.outputs["Color"]

    src = material_props(_textured("ByName", attribute)).source
    assert src.kind == "ATTRIBUTE" and src.attribute == "Paint"


def _group(name: str):
    """A node group 'name': input Tint (color), output Shader = Principled BSDF whose Base
    Color is Tint, Roughness 1 and IOR 1 (no specular layer: albedo = Tint)."""
    group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    iface = group.interface
    iface.new_socket("Tint", in_out="INPUT", socket_type="NodeSocketColor")
    iface.new_socket("Shader", in_out="OUTPUT", socket_type="NodeSocketShader")
    inp = group.nodes.new("NodeGroupInput")
    out = group.nodes.new("NodeGroupOutput")
    bsdf = group.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["IOR"].default_value = 1.0
    bsdf.inputs["Roughness"].default_value = 1.0
    group.links.new(inp.outputs["Tint"], bsdf.inputs["Base Color"])
    group.links.new(bsdf.outputs[0], out.inputs["Shader"])
    return group


@pytest.mark.parametrize("linked", [False, True])
def test_bsdf_inside_a_node_group(fresh_scene, linked):
    """Production materials live in node groups: the BSDF inside is read, with the group
    node's input (a constant, or an RGB node outside the group) as its color."""
    group = _group("Painted")

    def build(nodes, links):
        node = nodes.new("ShaderNodeGroup")
        node.node_tree = group
        if linked:
            rgb = nodes.new("ShaderNodeRGB")
            rgb.outputs[0].default_value = (0.2, 0.4, 0.6, 1.0)
            links.new(rgb.outputs[0], node.inputs["Tint"])
        else:
            node.inputs["Tint"].default_value = (0.2, 0.4, 0.6, 1.0)
        return node.outputs["Shader"]

    props = material_props(_tree("Grouped", build))
    assert props.albedo == pytest.approx((0.2, 0.4, 0.6), abs=1e-4)
    assert not props.warnings
