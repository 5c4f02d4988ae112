"""Extraction from the evaluated depsgraph: transforms, modifiers, instances, bad input."""

from __future__ import annotations

import bpy  # noqa: I001
import numpy as np
import pytest

from addon.blender.extract import extract_scene


def _extract(scene, **kwargs):
    return extract_scene(scene, bpy.context.evaluated_depsgraph_get(), **kwargs)


def _cube(name="Cube", size=2.0, **kwargs):
    bpy.ops.mesh.primitive_cube_add(size=size, **kwargs)
    obj = bpy.context.object
    obj.name = name
    return obj


def _mesh(name, verts, faces, location=(0.0, 0.0, 0.0)):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _world_triangles(ex):
    """float64 (T, 3, 3) world positions (the extraction stores them relative to origin)."""
    return ex.scene.triangle_vertices.astype(np.float64) + ex.origin


def _geometric_normals(tv):
    n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _assert_outward(ex, center):
    """Geometric and shading normals of every triangle point away from `center`."""
    tv = _world_triangles(ex)
    outward = tv.mean(axis=1) - np.asarray(center)
    geo = _geometric_normals(tv)
    assert np.all((geo * outward).sum(1) > 0)
    shading = ex.scene.triangle_normals.astype(np.float64)
    assert np.all((shading * outward[:, None, :]).sum(2) > 0)
    assert np.allclose(np.linalg.norm(shading, axis=2), 1.0, atol=1e-5)


def test_cube_world_matrix(fresh_scene):
    cube = _cube(location=(1.0, 2.0, 3.0), rotation=(0.3, 0.2, 0.1))
    cube.scale = (2.0, 1.0, 1.0)  # 4 x 2 x 2 box
    ex = _extract(fresh_scene)
    sa = ex.scene
    assert sa.triangle_count == 12
    assert sa.object_names == ("Cube",)
    assert sa.triangle_area().sum() == pytest.approx(2 * (4 * 2 + 4 * 2 + 2 * 2), rel=1e-5)
    tv = _world_triangles(ex)
    assert np.allclose(tv.reshape(-1, 3).mean(0), (1.0, 2.0, 3.0), atol=1e-5)
    m = np.array(cube.matrix_world)
    local = (tv.reshape(-1, 3) - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
    assert np.allclose(np.abs(local), 1.0, atol=1e-5)  # every vertex is a corner of the cube
    _assert_outward(ex, (1.0, 2.0, 3.0))
    assert len(ex.targets) == 1 and ex.targets[0].object_name == "Cube"


def test_negative_scale_keeps_normals_outward(fresh_scene):
    cube = _cube(location=(0.0, 0.0, 0.0))
    cube.scale = (-1.0, 1.0, 2.0)
    ex = _extract(fresh_scene)
    assert ex.scene.triangle_count == 12
    assert ex.scene.triangle_area().sum() == pytest.approx(2 * (4 + 8 + 8), rel=1e-5)
    _assert_outward(ex, (0.0, 0.0, 0.0))
    target = ex.targets[0]
    corner_pos = target.position[target.corner_point] + ex.origin
    assert np.all((target.corner_normal * corner_pos).sum(1) > 0)


def test_array_and_subdivision_modifiers(fresh_scene):
    arr = _cube("Arrayed", location=(0.0, 0.0, 0.0))
    mod = arr.modifiers.new("Array", "ARRAY")
    mod.count = 3
    mod.relative_offset_displace = (1.5, 0.0, 0.0)
    sub = _cube("Subdivided", location=(0.0, 10.0, 0.0))
    sub.modifiers.new("Subsurf", "SUBSURF").levels = 1
    ex = _extract(fresh_scene)
    owner = np.array(ex.scene.object_names)[ex.scene.triangle_object]
    assert np.sum(owner == "Arrayed") == 36
    assert np.sum(owner == "Subdivided") == 6 * 4 * 2
    areas = ex.scene.triangle_area()
    assert areas[owner == "Arrayed"].sum() == pytest.approx(3 * 24.0, rel=1e-5)
    assert 4 * np.pi * 0.5 < areas[owner == "Subdivided"].sum() < 24.0
    targets = {t.object_name: t for t in ex.targets}
    # The color attribute goes on the original mesh: 24 corners each, projected on the surface.
    for name in ("Arrayed", "Subdivided"):
        assert targets[name].projected
        assert targets[name].corner_normal.shape == (24, 3)
        assert targets[name].corner_vertex.shape == (24,)
    sub_target = targets["Subdivided"]
    pos = sub_target.position[sub_target.corner_point] + ex.origin - (0.0, 10.0, 0.0)
    assert np.all(np.linalg.norm(pos, axis=1) < np.sqrt(3.0) - 0.2)  # pulled in by the subsurf
    assert np.all((sub_target.corner_normal * pos).sum(1) > 0)


def test_deforming_modifier_maps_corners_directly(fresh_scene):
    cube = _cube()
    mod = cube.modifiers.new("Displace", "DISPLACE")  # no texture: a shift of 0.5 along X
    mod.direction, mod.mid_level, mod.strength = "X", 0.0, 0.5
    ex = _extract(fresh_scene)
    target = ex.targets[0]
    assert not target.projected
    assert ex.scene.triangle_area().sum() == pytest.approx(24.0, rel=1e-5)
    corner_pos = target.position[target.corner_point] + ex.origin
    assert np.allclose(corner_pos.mean(0), (0.5, 0.0, 0.0), atol=1e-5)


def test_instanced_collection(fresh_scene):
    coll = bpy.data.collections.new("Props")  # not linked to the scene: only its instances show
    mesh = bpy.data.meshes.new("PropMesh")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [], [(0, 1, 2, 3)])
    coll.objects.link(bpy.data.objects.new("Prop", mesh))
    for i, x in enumerate((5.0, -5.0)):
        empty = bpy.data.objects.new(f"Instancer{i}", None)
        empty.instance_type = "COLLECTION"
        empty.instance_collection = coll
        empty.location = (x, 0.0, 0.0)
        fresh_scene.collection.objects.link(empty)
    ex = _extract(fresh_scene)
    assert ex.scene.triangle_count == 4
    assert sorted(ex.scene.object_names) == ["Instancer0/Prop", "Instancer1/Prop"]
    xs = sorted(_world_triangles(ex)[:, :, 0].mean(1).round(3).tolist())
    assert xs[0] < -4 and xs[-1] > 5
    assert ex.targets == []  # instances cast light but are not written to


def test_curve_and_text_are_included(fresh_scene):
    bpy.ops.curve.primitive_bezier_circle_add(location=(0.0, 0.0, 0.0))
    bpy.context.object.name = "Tube"
    bpy.context.object.data.extrude = 0.25
    bpy.ops.object.text_add(location=(5.0, 0.0, 0.0))
    bpy.context.object.name = "Label"
    bpy.ops.curve.primitive_bezier_circle_add(location=(0.0, 5.0, 0.0))
    bpy.context.object.name = "FlatCurve"  # no extrude, no bevel: no faces
    ex = _extract(fresh_scene)
    names = set(ex.scene.object_names)
    assert {"Tube", "Label"} <= names
    assert "FlatCurve" not in names
    assert any("'FlatCurve'" in m and "no faces" in m for m in ex.messages)
    owner = np.array(ex.scene.object_names)[ex.scene.triangle_object]
    assert np.sum(owner == "Label") > 20
    assert ex.targets == []  # only mesh objects can hold a color attribute


def test_hidden_from_render_is_skipped(fresh_scene):
    _cube("Visible")
    _cube("HiddenObject", location=(5.0, 0.0, 0.0)).hide_render = True
    coll = bpy.data.collections.new("HiddenCollection")
    fresh_scene.collection.children.link(coll)
    coll.hide_render = True
    bpy.ops.mesh.primitive_cube_add(location=(0.0, 5.0, 0.0))
    inside = bpy.context.object
    inside.name = "InHiddenCollection"
    for c in list(inside.users_collection):
        c.objects.unlink(inside)
    coll.objects.link(inside)
    ex = _extract(fresh_scene)
    assert ex.scene.object_names == ("Visible",)
    assert [t.object_name for t in ex.targets] == ["Visible"]


def test_mesh_without_faces(fresh_scene):
    _mesh("Points", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [])
    _cube()
    ex = _extract(fresh_scene)
    assert ex.scene.object_names == ("Cube",)
    assert any("'Points'" in m and "no faces" in m for m in ex.messages)


def test_zero_area_face_is_skipped(fresh_scene):
    verts = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 1, 0)]
    _mesh("Sliver", verts, [(0, 1, 2), (0, 1, 3)])
    ex = _extract(fresh_scene)
    assert ex.scene.triangle_count == 1
    assert ex.scene.triangle_area().sum() == pytest.approx(0.5)
    assert any("'Sliver'" in m and "1 zero-area" in m for m in ex.messages)
    target = ex.targets[0]
    assert target.corner_normal.shape == (6, 3)  # the sliver's corners still get a value
    assert np.all(np.isfinite(target.corner_normal))


def test_all_zero_area_object_is_skipped(fresh_scene):
    _mesh("Line", [(0, 0, 0), (1, 0, 0), (2, 0, 0)], [(0, 1, 2)])
    _cube()
    ex = _extract(fresh_scene)
    assert ex.scene.object_names == ("Cube",)
    assert any("'Line'" in m and "no faces with area" in m for m in ex.messages)


def test_far_from_origin_keeps_precision(fresh_scene):
    _cube("Far", size=0.01, location=(1.0e6, -1.0e6, 3.0e5))
    ex = _extract(fresh_scene)
    assert np.allclose(ex.origin, (1.0e6, -1.0e6, 3.0e5), atol=1e-3)
    areas = ex.scene.triangle_area()
    assert areas.sum() == pytest.approx(6 * 1e-4, rel=1e-4)
    assert np.allclose(areas, 1e-4 / 2, rtol=1e-3)
    _assert_outward(ex, (1.0e6, -1.0e6, 3.0e5))


def test_no_lights_warns(fresh_scene):
    _cube()
    ex = _extract(fresh_scene)
    assert any("no lights" in m for m in ex.messages)
    bpy.ops.object.light_add(type="POINT", location=(0.0, 0.0, 4.0))
    ex = _extract(fresh_scene)
    assert not any("no lights" in m for m in ex.messages)


def test_emission_counts_as_light(fresh_scene):
    cube = _cube()
    mat = bpy.data.materials.new("Glow")
    nodes = mat.node_tree.nodes
    nodes["Principled BSDF"].inputs["Emission Strength"].default_value = 2.0
    cube.data.materials.append(mat)
    ex = _extract(fresh_scene)
    assert not any("no lights" in m for m in ex.messages)
    row = ex.scene.material_names.index("Glow")
    assert np.all(ex.scene.triangle_material == row)
    assert np.allclose(ex.scene.material_emission[row], 2.0)


def test_selected_only_targets(fresh_scene):
    a = _cube("A")
    b = _cube("B", location=(4.0, 0.0, 0.0))
    a.select_set(False)
    b.select_set(True)
    ex = _extract(fresh_scene, want_target=lambda obj: obj.select_get())
    assert sorted(ex.scene.object_names) == ["A", "B"]  # both cast light
    assert [t.object_name for t in ex.targets] == ["B"]


def test_hidden_in_viewport_is_reported(fresh_scene):
    _cube("Shown")
    _cube("EyeClosed", location=(4.0, 0.0, 0.0)).hide_set(True)
    ex = _extract(fresh_scene)
    assert ex.scene.object_names == ("Shown",)
    assert any("'EyeClosed'" in m and "hidden in the viewport" in m for m in ex.messages)


def test_geometry_nodes_instances(fresh_scene):
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    plane = bpy.context.object
    tree = bpy.data.node_groups.new("Scatter", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    group_in, group_out = tree.nodes.new("NodeGroupInput"), tree.nodes.new("NodeGroupOutput")
    on_points = tree.nodes.new("GeometryNodeInstanceOnPoints")
    box = tree.nodes.new("GeometryNodeMeshCube")
    box.inputs["Size"].default_value = (0.2, 0.2, 0.2)
    tree.links.new(group_in.outputs[0], on_points.inputs["Points"])
    tree.links.new(box.outputs["Mesh"], on_points.inputs["Instance"])
    tree.links.new(on_points.outputs["Instances"], group_out.inputs[0])
    plane.modifiers.new("Scatter", "NODES").node_group = tree
    ex = _extract(fresh_scene)
    assert ex.scene.triangle_count == 4 * 12  # a box on each of the plane's 4 vertices
    assert ex.scene.triangle_area().sum() == pytest.approx(4 * 6 * 0.04, rel=1e-5)
    assert not any("no faces" in m for m in ex.messages)
    assert ex.targets == []  # the evaluated plane has no mesh of its own to write to


def test_corner_face_centers(fresh_scene):
    _cube(location=(3.0, 0.0, 0.0))
    ex = _extract(fresh_scene)
    target = ex.targets[0]
    center = target.corner_face_center + ex.origin - (3.0, 0.0, 0.0)
    # Each face center lies on one axis at distance 1, along the corner's (flat) normal.
    assert np.allclose(np.sort(np.abs(center), axis=1), (0.0, 0.0, 1.0), atol=1e-6)
    assert np.allclose(center, target.corner_normal, atol=1e-6)
