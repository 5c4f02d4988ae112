"""Pre-flight checks of the Bake button (issue 5, item 3): `PBGI_OT_bake.poll()` says why a bake
cannot start (nothing to bake, no UV map for Image Textures, Edit Mode, no OpenCL device, a
bake running), naming the object or setting and the fix, and the operator checks again before
it starts."""

from __future__ import annotations

import types

import bpy  # noqa: I001  (bpy first)
import pytest

from addon.blender import devices, preflight, state
from addon.blender.operators import PBGI_OT_bake


def _problem() -> str | None:
    return preflight.bake_problem(bpy.context.scene, bpy.context.view_layer)


def _cube(name: str, *, uvs: bool = True, location=(0.0, 0.0, 0.0)):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=location, calc_uvs=uvs)
    obj = bpy.context.object
    obj.name = name
    if not uvs:
        while obj.data.uv_layers:
            obj.data.uv_layers.remove(obj.data.uv_layers[0])
    return obj


def _poll_error() -> str:
    with pytest.raises(RuntimeError) as info:
        bpy.ops.pbgi.bake()
    return str(info.value)


def test_empty_scene_has_nothing_to_bake(fresh_scene):
    bpy.ops.object.light_add(type="POINT")
    bpy.ops.object.camera_add()
    assert not PBGI_OT_bake.poll(bpy.context)
    message = _poll_error()
    assert "poll()" in message and "Nothing to bake" in message and "Add a mesh" in message


@pytest.mark.parametrize("hide", ["render", "viewport", "collection_render", "excluded",
                                  "no_faces"])
def test_hidden_or_faceless_meshes_do_not_count(fresh_scene, hide):
    cube = _cube("Cube")
    assert _problem() is None
    if hide == "render":
        cube.hide_render = True
    elif hide == "viewport":
        cube.hide_set(True)
    elif hide in ("collection_render", "excluded"):
        coll = bpy.data.collections.new("Hidden")
        fresh_scene.collection.children.link(coll)
        coll.objects.link(cube)
        fresh_scene.collection.objects.unlink(cube)
        assert _problem() is None  # moved, still visible
        if hide == "collection_render":
            coll.hide_render = True
        else:
            bpy.context.view_layer.layer_collection.children["Hidden"].exclude = True
    else:
        cube.data = bpy.data.meshes.new("Empty")
    assert "Nothing to bake" in _problem()


def test_faceless_mesh_with_modifiers_is_left_to_the_bake(fresh_scene):
    """Modifiers may make faces (poll reads no evaluated data): the bake itself decides."""
    cube = _cube("Cube")
    cube.data = bpy.data.meshes.new("Empty")
    cube.modifiers.new("Nodes", "NODES")
    assert _problem() is None


def test_selected_only_needs_a_selected_mesh(fresh_scene):
    cube = _cube("Cube")
    fresh_scene.pbgi.selected_only = True
    cube.select_set(False)
    message = _poll_error()
    assert "no selected visible mesh" in message and "Selected Only" in message
    cube.select_set(True)
    assert _problem() is None
    fresh_scene.pbgi.selected_only = False
    cube.select_set(False)
    assert _problem() is None


def test_image_textures_need_a_uv_map(fresh_scene):
    no_uv = _cube("NoUV", uvs=False)
    assert _problem() is None  # the Color Attribute target needs none
    fresh_scene.pbgi.target = "IMAGE_TEXTURES"
    message = _poll_error()
    assert "'NoUV'" in message and "no UV map" in message
    assert "Unwrap" in message and "Color Attribute" in message
    _cube("NoUV2", uvs=False, location=(-2.0, 0.0, 0.0))
    assert "(and 1 more)" in _problem()
    # One object with a UV map is something to bake: the others are left out by the bake,
    # which names them in its report (tests/blender/test_image_target.py).
    _cube("WithUV", location=(2.0, 0.0, 0.0))
    assert _problem() is None
    # Selected Only: only the objects baked count.
    fresh_scene.pbgi.selected_only = True
    for obj in fresh_scene.objects:
        obj.select_set(obj == no_uv)
    assert "'NoUV'" in _problem()


def test_named_uv_map_must_exist(fresh_scene):
    cube = _cube("Cube")
    settings = fresh_scene.pbgi
    settings.target = "IMAGE_TEXTURES"
    settings.uv_layer = "Lightmap"
    message = _problem()
    assert "'Cube'" in message and "'Lightmap'" in message and "UV Map setting" in message
    cube.data.uv_layers.new(name="Lightmap")
    assert _problem() is None


def test_edit_mode_is_named(fresh_scene):
    cube = _cube("Cube")
    bpy.context.view_layer.objects.active = cube
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        message = _problem()
        assert "'Cube'" in message and "Edit Mode" in message and "Object Mode" in message
        # The bake itself (a script calling it past poll()) says the same (issue 13: the
        # texts had drifted apart).
        from addon.blender.bake_scene import prepare_bake

        with pytest.raises(Exception) as exc:
            prepare_bake(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
        assert str(exc.value) == message
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    assert _problem() is None


def test_nothing_to_bake_says_the_same_in_poll_and_in_the_bake(fresh_scene):
    from addon.blender.bake_scene import prepare_bake

    bpy.ops.object.light_add(type="POINT")
    message = _problem()
    with pytest.raises(Exception) as exc:
        prepare_bake(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    assert str(exc.value) == message and message.startswith("Nothing to bake")


def test_no_opencl_device_is_the_first_problem(fresh_scene, monkeypatch):
    from addon.core import cl_runtime

    monkeypatch.setattr(cl_runtime, "_all_devices", lambda: [])
    try:
        devices.refresh_devices()
        message = _poll_error()
        assert "No OpenCL device found" in message and "driver" in message
    finally:
        monkeypatch.undo()
        devices.refresh_devices()
    assert "Nothing to bake" in _problem()


def test_a_running_bake_blocks_another(fresh_scene):
    _cube("Cube")
    state.set_running(object())
    try:
        assert "running" in _problem() and "Esc" in _problem()
    finally:
        state.set_running(None)
    assert _problem() is None


def test_operator_checks_again_before_starting(fresh_scene):
    """execute() and invoke() run the same checks (the scene may change after poll)."""
    reports = []
    op = types.SimpleNamespace(report=lambda kind, msg: reports.append((kind, msg)))
    assert PBGI_OT_bake._preflight(op, bpy.context) is False
    assert reports and reports[0][0] == {"ERROR"} and "Nothing to bake" in reports[0][1]
    _cube("Cube")
    reports.clear()
    assert PBGI_OT_bake._preflight(op, bpy.context) is True and not reports
    assert bpy.ops.pbgi.bake() == {"FINISHED"}



def test_empty_attribute_name_is_refused_by_poll(fresh_scene):
    _cube("Cube")
    fresh_scene.pbgi.attribute_name = "  "
    assert not PBGI_OT_bake.poll(bpy.context)
    assert "Attribute name is empty" in _problem()


def test_lightmap_uvs_let_objects_without_uvs_bake(fresh_scene):
    _cube("Cube", uvs=False)
    fresh_scene.pbgi.target = "IMAGE_TEXTURES"
    assert "has no UV map" in _problem()
    fresh_scene.pbgi.create_lightmap_uvs = True
    assert _problem() is None


def test_a_bake_from_another_thread_is_refused(fresh_scene):
    """Two threads baking at once crashed Blender (issue 14): poll() refuses any thread but
    the main one, with the way to do it."""
    import threading

    _cube("Cube")
    errors = []

    def bake():
        try:
            bpy.ops.pbgi.bake()
        except RuntimeError as exc:
            errors.append(str(exc))

    worker = threading.Thread(target=bake)
    worker.start()
    worker.join(60)
    assert errors and "main thread" in errors[0]
    assert "PBGI" not in bpy.data.objects["Cube"].data.color_attributes
