"""Never lose a bake (issue 14): a failed re-bake keeps the old images and files, image files
never collide (object names that clean to one name, two .blend files in one folder), and what
the user makes after Clear is theirs."""

from __future__ import annotations

import errno
from pathlib import Path

import bpy  # noqa: I001
import numpy as np
import pytest

import scenes
from addon.blender.bake_scene import bake_scene
from addon.core import exr
from addon.core.errors import PbgiError
from readback import attribute_rgba, image_rgba

FAST = {"target": "IMAGE_TEXTURES", "surfel_budget": 2000, "light_samples": 4,
        "world_samples": 4, "image_size": 32}


def _bake(**override):
    return bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                      {**FAST, **override})


def _uv_plane(name: str, x: float):
    """A 1 m plane at x (height x / 2) with a UV map filling the unit square."""
    obj = scenes.receiver_plane(name, size=1.0, subdivisions=2)
    obj.location = (x, 0.0, 0.5 * x)
    layer = obj.data.uv_layers.new(name="UVMap")
    co = np.empty(len(obj.data.vertices) * 3)
    obj.data.vertices.foreach_get("co", co)
    cv = np.empty(len(obj.data.loops), np.int32)
    obj.data.loops.foreach_get("vertex_index", cv)
    layer.data.foreach_set("uv", (co.reshape(-1, 3)[cv, :2] + 0.5).astype(np.float32).ravel())
    return obj


def _lit(names_heights, tmp_path, blend="scene.blend"):
    for name, z in names_heights:
        _uv_plane(name, z)
    scenes.add_light("POINT", location=(0.0, 0.0, 3.0))
    bpy.data.lights["Light"].energy = 300.0
    path = tmp_path / blend
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_failed_rebake_keeps_the_old_images_and_files(fresh_scene, tmp_path, monkeypatch):
    path = _lit([("A", 0.0), ("B", 1.2), ("C", 2.4)], tmp_path)
    _bake()
    folder = path.parent / "pbgi" / "scene"
    before_files = _files(folder)
    before = {n: image_rgba(bpy.data.images[f"{n}_PBGI"]) for n in "ABC"}
    assert len(before_files) == 3
    calls = []
    real = exr.write_exr

    def full_disk(target, rgb, **kw):
        calls.append(target)
        if len(calls) == 2:  # the second file: the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(target, rgb, **kw)

    monkeypatch.setattr(exr, "write_exr", full_disk)
    with pytest.raises(PbgiError, match="No space left"):
        _bake(image_size=64)
    assert _files(folder) == before_files  # no file replaced, no temporary left behind
    for n in "ABC":
        image = bpy.data.images[f"{n}_PBGI"]
        assert tuple(image.size) == (32, 32)
        np.testing.assert_array_equal(image_rgba(image), before[n])


def test_object_names_that_clean_alike_get_their_own_files(fresh_scene, tmp_path):
    names = ["Box.001", "Box_001", "Box 001"]
    path = _lit([(n, 1.2 * k) for k, n in enumerate(names)], tmp_path)
    report = _bake()
    assert sorted(report.images) == sorted(f"{n}_PBGI" for n in names)
    files = {bpy.data.images[f"{n}_PBGI"].filepath_raw for n in names}
    assert len(files) == 3
    means = {n: float(image_rgba(bpy.data.images[f"{n}_PBGI"])[..., :3].mean()) for n in names}
    assert len({round(m, 6) for m in means.values()}) == 3  # each holds its own plane's light
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    for n in names:
        again = float(image_rgba(bpy.data.images[f"{n}_PBGI"])[..., :3].mean())
        assert again == pytest.approx(means[n], rel=1e-6)


def test_two_blend_files_in_one_folder_keep_their_own_lightmaps(fresh_scene, tmp_path):
    kitchen = _lit([("Floor", 0.0)], tmp_path, "kitchen.blend")
    _bake()
    bpy.ops.wm.save_mainfile()
    kitchen_image = image_rgba(bpy.data.images["Floor_PBGI"])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _uv_plane("Floor", 0.0)
    scenes.add_light("POINT", location=(0.0, 0.0, 1.0))  # a different light: other values
    bpy.data.lights["Light"].energy = 50.0
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "garage.blend"))
    _bake()
    bpy.ops.wm.save_mainfile()
    assert (tmp_path / "pbgi" / "kitchen" / "Floor_PBGI.exr").is_file()
    assert (tmp_path / "pbgi" / "garage" / "Floor_PBGI.exr").is_file()
    bpy.ops.wm.open_mainfile(filepath=str(kitchen))
    np.testing.assert_array_equal(image_rgba(bpy.data.images["Floor_PBGI"]), kitchen_image)


def test_an_attribute_the_user_makes_after_clear_is_theirs(fresh_scene):
    obj = scenes.receiver_plane("Plane", size=2.0, subdivisions=2)
    scenes.add_light("POINT", location=(0.0, 0.0, 2.0))
    settings = {"target": "VERTEX_COLORS", "surfel_budget": 2000}
    bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), settings)
    assert bpy.ops.pbgi.clear() == {"FINISHED"}
    mine = obj.data.color_attributes.new("PBGI", "BYTE_COLOR", "POINT")
    mine.data.foreach_set("color", np.full(len(mine.data) * 4, 0.25, np.float32))
    with pytest.raises(PbgiError, match="pbgi did not make"):
        bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), settings)
    assert bpy.ops.pbgi.clear() == {"FINISHED"}
    kept = obj.data.color_attributes.get("PBGI")
    assert kept is not None and kept.data_type == "BYTE_COLOR"
    np.testing.assert_allclose(attribute_rgba(kept)[:, 0], 0.25, atol=2 / 255)


def test_an_attribute_replaced_by_the_user_under_pbgis_name_is_theirs(fresh_scene):
    """The ownership record says which attribute pbgi made (type and domain): a user who
    removes it and makes their own of that name without Clear keeps theirs too."""
    obj = scenes.receiver_plane("Plane", size=2.0, subdivisions=2)
    scenes.add_light("POINT", location=(0.0, 0.0, 2.0))
    settings = {"target": "VERTEX_COLORS", "surfel_budget": 2000}
    bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), settings)
    obj.data.color_attributes.remove(obj.data.color_attributes["PBGI"])
    obj.data.color_attributes.new("PBGI", "BYTE_COLOR", "POINT")
    with pytest.raises(PbgiError, match="pbgi did not make"):
        bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), settings)
    assert bpy.ops.pbgi.clear() == {"FINISHED"}
    assert obj.data.color_attributes.get("PBGI") is not None


def test_a_mesh_shared_with_another_scene_is_named(fresh_scene):
    """Baking scene B rewrites the attribute of a mesh scene A shows too: the report says so
    and names scene A and the fix."""
    obj = scenes.receiver_plane("Plane", size=2.0, subdivisions=2)
    scenes.add_light("POINT", location=(0.0, 0.0, 2.0))
    other = bpy.data.scenes.new("Other")
    twin = bpy.data.objects.new("PlaneTwin", obj.data)
    other.collection.objects.link(twin)
    report = bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                        {"target": "VERTEX_COLORS", "surfel_budget": 2000})
    assert any("also in scene 'Other'" in m and "single-user" in m for m in report.messages)


@pytest.mark.parametrize("culprit", ["light", "world", "emission", "uv"])
def test_non_finite_inputs_name_the_culprit_and_bake_the_rest(fresh_scene, culprit):
    """A NaN light strength, world strength, emission strength or UV: the bake goes on
    without it and the report names it and the fix (issue 14: 'unexpected error')."""
    plane = _uv_plane("Plane", 0.0)
    scenes.add_light("POINT", location=(0.0, 0.0, 2.0))
    bpy.data.lights["Light"].energy = 100.0
    other = _uv_plane("Other", 1.2)
    if culprit == "light":
        scenes.add_light("POINT", name="Broken", location=(1.0, 0.0, 2.0))
        bpy.data.lights["Broken"].energy = float("nan")
        expect = "Light 'Broken'"
    elif culprit == "world":
        world = bpy.data.worlds.new("Sky")
        if world.node_tree is None:  # Blender before 5.0
            world.use_nodes = True
        world.node_tree.nodes["Background"].inputs["Strength"].default_value = float("nan")
        bpy.context.scene.world = world
        expect = "World 'Sky'"
    elif culprit == "emission":
        mat = scenes.emission_material("Glow", strength=1.0)
        next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeEmission").inputs[
            "Strength"].default_value = float("nan")  # (inf is stored as FLT_MAX)
        other.data.materials.clear()
        other.data.materials.append(mat)
        expect = "Material 'Glow'"
    else:
        uv = np.empty(len(other.data.loops) * 2, np.float32)
        other.data.uv_layers["UVMap"].data.foreach_get("uv", uv)
        uv[0] = np.nan
        other.data.uv_layers["UVMap"].data.foreach_set("uv", uv)
        expect = "Object 'Other'"
    report = _bake()
    assert any(expect in m and ("NaN" in m) for m in report.messages), report.messages
    values = image_rgba(bpy.data.images["Plane_PBGI"])[..., :3]
    assert np.all(np.isfinite(values)) and values.max() > 0
    assert plane.name in report.baked


@pytest.mark.parametrize("name", ["material_index", "sharp_edge"])
def test_a_builtin_attribute_name_is_refused_before_the_bake(fresh_scene, name):
    """Names Blender keeps for its own attributes, absent from the mesh: refused up front
    with the object and the fix (issue 14: the whole bake ran, then AttributeError)."""
    obj = scenes.receiver_plane("Plane", size=2.0, subdivisions=2)
    scenes.add_light("POINT", location=(0.0, 0.0, 2.0))
    before = sorted(a.name for a in obj.data.attributes)
    with pytest.raises(PbgiError) as exc:
        bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                   {"target": "VERTEX_COLORS", "attribute_name": name, "surfel_budget": 2000})
    assert "'Plane'" in str(exc.value) and name in str(exc.value)
    assert "choose another name" in str(exc.value)
    assert sorted(a.name for a in obj.data.attributes) == before


def test_a_zero_scale_mesh_alone_says_why_nothing_bakes(fresh_scene):
    """Issue 14: 'Nothing to bake' hid the reason, a zero scale."""
    obj = scenes.receiver_plane("Flat", size=2.0, subdivisions=2)
    obj.scale = (0.0, 0.0, 0.0)
    scenes.add_light("POINT", location=(0.0, 0.0, 2.0))
    with pytest.raises(PbgiError) as exc:
        bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                   {"target": "VERTEX_COLORS", "surfel_budget": 2000})
    assert "Nothing to bake" in str(exc.value)
    assert "'Flat'" in str(exc.value) and "scale" in str(exc.value)


def test_emission_beyond_float32_is_baked_at_the_limit_with_a_warning(fresh_scene):
    """An emitter of 1e22 baked 0 without a word (float32 sums overflow): now the material is
    named, and the bake is that of the largest emission pbgi holds (MAX_EMISSION)."""
    from addon.core.scene import MAX_EMISSION

    floor = scenes.receiver_plane("Floor", size=2.0, subdivisions=2)
    mat = scenes.emission_material("Hot", strength=1.0)
    strength = next(n for n in mat.node_tree.nodes
                    if n.bl_idname == "ShaderNodeEmission").inputs["Strength"]
    strength.default_value = 1e22
    lamp = scenes.receiver_plane("Lamp", size=1.0, subdivisions=1, material=mat)
    lamp.location = (0.0, 0.0, 1.0)
    lamp.rotation_euler = (np.pi, 0.0, 0.0)
    settings = {"target": "VERTEX_COLORS", "surfel_budget": 2000, "use_pass_color": False,
                "use_pass_indirect": False}
    report = bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), settings)
    assert any("Material 'Hot'" in m and "1e+20" in m for m in report.messages), report.messages
    hot = attribute_rgba(floor.data.color_attributes["PBGI"])[:, :3]
    strength.default_value = MAX_EMISSION
    bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
               {**settings, "overwrite": True})
    limit = attribute_rgba(floor.data.color_attributes["PBGI"])[:, :3]
    assert np.all(np.isfinite(hot)) and hot.max() > 0.1 * MAX_EMISSION
    np.testing.assert_allclose(hot, limit, rtol=1e-4)
    assert not any("Material 'Hot'" in m for m in _messages_at(settings))  # at the limit: fine


def _messages_at(settings):
    return bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                      {**settings, "overwrite": True}).messages


def test_a_linked_library_mesh_is_left_out_and_the_rest_bakes(fresh_scene, tmp_path):
    """Issue 14: one linked-library mesh blocked the bake of every local object. It is
    left out with a message, and it still shades the others (its shadow on the floor)."""
    roof = scenes.receiver_plane("Roof", size=1.0, subdivisions=2)
    roof.location.z = 1.5
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "library.blend"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(str(tmp_path / "library.blend"), link=True) as (_, linked):
        linked.objects = ["Roof"]
    roof = linked.objects[0]
    bpy.context.scene.collection.objects.link(roof)
    bpy.context.view_layer.update()
    assert roof.library is not None and roof.data.library is not None
    floor = scenes.receiver_plane("Floor", size=3.0, subdivisions=6)
    scenes.add_light("POINT", location=(0.0, 0.0, 3.0))
    bpy.data.lights["Light"].energy = 300.0
    report = bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                        {"target": "VERTEX_COLORS", "surfel_budget": 4000,
                         "use_pass_indirect": False, "attribute_domain": "POINT"})
    assert report.baked == ["Floor"]
    assert any("'Roof'" in m and "linked from library" in m and "Make Local" in m
               for m in report.messages), report.messages
    value = attribute_rgba(floor.data.color_attributes["PBGI"])[:, 0]
    co = np.array([v.co[:] for v in floor.data.vertices])
    center = np.argmin(np.linalg.norm(co[:, :2], axis=1))
    assert value[center] < 0.1 * value.max()  # in the linked roof's shadow
