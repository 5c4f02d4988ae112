"""Viewport preview (issue 5, item 6): `scene.pbgi.show_preview` shows the baked attribute in
every 3D Viewport's Solid shading, or the baked image in every Image Editor, changes no
material, and puts back what each viewport showed when turned off.

The factory startup file's screens exist in background mode (no window needed), so these run
on real `View3DShading` and `SpaceImageEditor` objects; the helpers are also checked on plain
stand-ins."""

from __future__ import annotations

import types

import bpy  # noqa: I001  (bpy first)
import pytest

from addon.blender import preview
from scenes import diffuse_material

ATTR = preview.ATTRIBUTE  # "VERTEX": Solid shading's "Attribute" color type


@pytest.fixture
def baked_scene(fresh_scene):
    """A floor and a cube with materials and a light, baked once (vertex target)."""
    preview.forget()
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4, size=4.0)
    bpy.context.object.name = "Floor"
    bpy.context.object.data.materials.append(diffuse_material("White", (0.8, 0.8, 0.8)))
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))
    bpy.context.object.name = "Cube"
    bpy.context.object.data.materials.append(diffuse_material("Red", (0.9, 0.1, 0.1)))
    bpy.ops.object.light_add(type="POINT", location=(1.0, -1.0, 3.0))
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    yield fresh_scene
    bpy.context.scene.pbgi.show_preview = False
    preview.forget()


def _color_types() -> list[str]:
    return [s.shading.color_type for s in preview.spaces("VIEW_3D")]


def _materials() -> dict:
    """Every material's nodes and links, and every object's material slots."""
    return {
        "nodes": {m.name: sorted((n.name, n.bl_idname) for n in m.node_tree.nodes)
                  for m in bpy.data.materials if m.node_tree},
        "links": {m.name: sorted((k.from_node.name, k.to_node.name) for k in m.node_tree.links)
                  for m in bpy.data.materials if m.node_tree},
        "slots": {o.name: [s.material.name if s.material else None for s in o.material_slots]
                  for o in bpy.data.objects},
    }


def test_startup_file_has_viewports(fresh_scene):
    """What the other tests rely on: 3D Viewports and Image Editors without a window."""
    assert len(list(preview.spaces("VIEW_3D"))) >= 5
    assert len(list(preview.spaces("IMAGE_EDITOR"))) >= 1


def test_attribute_helpers_remember_and_restore():
    memo = {}
    shading = types.SimpleNamespace(color_type="TEXTURE")
    preview.show_attribute(shading, memo, 1)
    assert shading.color_type == ATTR and memo == {1: "TEXTURE"}
    preview.show_attribute(shading, memo, 1)  # twice: the first remembered value stays
    assert memo == {1: "TEXTURE"}
    preview.hide_attribute(shading, memo, 1)
    assert shading.color_type == "TEXTURE" and memo == {}
    # Already showing attributes: nothing to put back.
    own = types.SimpleNamespace(color_type=ATTR)
    preview.show_attribute(own, memo, 2)
    preview.hide_attribute(own, memo, 2)
    assert own.color_type == ATTR
    # The user picked another color type meanwhile: it stays.
    changed = types.SimpleNamespace(color_type="SINGLE")
    preview.show_attribute(changed, memo, 3)
    changed.color_type = "OBJECT"
    preview.hide_attribute(changed, memo, 3)
    assert changed.color_type == "OBJECT"
    # Never seen (a file saved with the preview on): Blender's default comes back.
    unseen = types.SimpleNamespace(color_type=ATTR)
    preview.hide_attribute(unseen, memo, 4)
    assert unseen.color_type == preview.FALLBACK_COLOR_TYPE


def test_vertex_preview_on_and_off(baked_scene):
    before = _color_types()
    assert ATTR not in before and len(set(before)) > 1  # MATERIAL and TEXTURE ones
    materials = _materials()
    floor = bpy.data.objects["Floor"].data
    user = floor.color_attributes.new("UserColors", "BYTE_COLOR", "POINT")
    floor.color_attributes.active_color = user
    baked_scene.pbgi.show_preview = True
    assert set(_color_types()) == {ATTR}
    for name in ("Floor", "Cube"):
        assert bpy.data.objects[name].data.color_attributes.active_color_name == "PBGI"
    assert "UserColors" in floor.color_attributes  # nothing removed
    baked_scene.pbgi.show_preview = False
    assert _color_types() == before
    assert _materials() == materials


def test_preview_follows_a_new_bake(baked_scene):
    baked_scene.pbgi.show_preview = True
    baked_scene.pbgi.attribute_name = "Second"
    cube = bpy.data.objects["Cube"].data
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    assert cube.color_attributes.active_color_name == "Second"
    cube.color_attributes.active_color_name = "PBGI"
    space = next(preview.spaces("VIEW_3D"))
    space.shading.color_type = "MATERIAL"  # a viewport changed meanwhile
    assert bpy.ops.pbgi.bake() == {"FINISHED"}  # the finished bake applies the preview again
    assert cube.color_attributes.active_color_name == "Second"
    assert space.shading.color_type == ATTR


def test_image_preview_shows_the_baked_image(baked_scene):
    settings = baked_scene.pbgi
    editors = list(preview.spaces("IMAGE_EDITOR"))
    own = bpy.data.images.new("UserImage", 4, 4)
    editors[0].image = own
    before = [s.image for s in editors]
    bpy.data.images.new("Floor_PBGI", 8, 8, float_buffer=True)  # what the image target writes
    cube_image = bpy.data.images.new("Cube_PBGI", 8, 8, float_buffer=True)
    bpy.context.view_layer.objects.active = bpy.data.objects["Cube"]
    settings.target = "IMAGE_TEXTURES"
    colors = _color_types()
    settings.show_preview = True
    assert all(s.image == cube_image for s in editors)  # the active object's image
    assert _color_types() == colors  # viewports untouched by the image preview
    settings.show_preview = False
    assert [s.image for s in editors] == before


def test_switching_target_while_previewing(baked_scene):
    settings = baked_scene.pbgi
    before = _color_types()
    settings.show_preview = True
    image = bpy.data.images.new("Floor_PBGI", 8, 8)
    settings.target = "IMAGE_TEXTURES"
    preview.apply(bpy.context, settings)
    assert _color_types() == before  # the attribute preview was put back
    assert all(s.image == image for s in preview.spaces("IMAGE_EDITOR"))


def test_panel_notes(fresh_scene):
    settings = fresh_scene.pbgi
    assert preview.notes(bpy.context, settings) == []
    settings.show_preview = True
    try:
        assert "Bake first" in preview.notes(bpy.context, settings)[0]
        settings.target = "IMAGE_TEXTURES"
        assert "Bake first" in preview.notes(bpy.context, settings)[0]
        bpy.ops.mesh.primitive_cube_add()
        bpy.data.images.new(f"{bpy.context.object.name}_PBGI", 4, 4)
        notes = preview.notes(bpy.context, settings)
        assert "Image Editor" in notes[0]  # the Layout screen has none: says to open one
    finally:
        settings.show_preview = False


def test_file_load_forgets_the_viewports(baked_scene):
    baked_scene.pbgi.show_preview = True
    assert preview._color_types
    assert preview.forget in bpy.app.handlers.load_post
    bpy.ops.wm.read_factory_settings(use_empty=True)  # runs load_post
    assert not preview._color_types
