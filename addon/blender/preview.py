"""Viewport preview of the baked result (`scene.pbgi.show_preview`), materials untouched.

- Color Attribute target: every 3D Viewport's Solid shading shows the active color attribute
  (`shading.color_type = 'VERTEX'`, labelled "Attribute" in Blender) and the baked attribute
  is made active on each baked mesh. The color type each viewport had is remembered and put
  back when the preview is turned off (unless the user changed it meanwhile).
- Image Textures target: every Image Editor shows the baked image of the active object (or of
  the first baked object); its previous image comes back when the preview is turned off.

The helpers take the shading or space objects themselves, so they work (and are tested) on
any object with those attributes; `apply()` walks every screen of `bpy.data`.
"""

from __future__ import annotations

from collections.abc import Iterator

import bpy
from bpy.app.handlers import persistent

from . import writeback

ATTRIBUTE = "VERTEX"  # the identifier of the "Attribute" color type of Solid shading
FALLBACK_COLOR_TYPE = "MATERIAL"  # Blender's default, for viewports we saw no earlier value of

# Viewport key -> what it showed before the preview. Keys are pointers, valid in this session
# only: `forget()` drops them when another file is loaded.
_color_types: dict[int, str] = {}
_images: dict[int, str | None] = {}


def spaces(kind: str) -> Iterator:
    """Every space of type `kind` ('VIEW_3D', 'IMAGE_EDITOR') in every screen."""
    for screen in bpy.data.screens:
        for area in screen.areas:
            for space in area.spaces:
                if space.type == kind:
                    yield space


def show_attribute(shading, memo: dict, key) -> None:
    """Make `shading` (a View3DShading) show color attributes, remembering its color type."""
    if shading.color_type != ATTRIBUTE:
        memo[key] = shading.color_type
        shading.color_type = ATTRIBUTE
    else:
        memo.setdefault(key, None)  # the user had it already: nothing to put back


def hide_attribute(shading, memo: dict, key) -> None:
    """Undo `show_attribute`: the remembered color type comes back, if the shading still shows
    attributes (a choice the user made meanwhile stays). Unseen viewports get the default."""
    previous = memo.pop(key, FALLBACK_COLOR_TYPE)
    if previous is not None and shading.color_type == ATTRIBUTE:
        shading.color_type = previous


def show_image(space, image, memo: dict, key) -> None:
    """Make an Image Editor `space` show `image`, remembering what it showed."""
    if key not in memo:
        memo[key] = space.image.name if space.image is not None else None
    space.image = image


def hide_image(space, memo: dict, key, baked_names: set[str]) -> None:
    """Undo `show_image` if the space still shows one of the baked images."""
    if key not in memo:
        return
    previous = memo.pop(key)
    if space.image is not None and space.image.name in baked_names:
        space.image = bpy.data.images.get(previous) if previous else None


def baked_meshes(scene, name: str) -> list:
    """Meshes of `scene` that hold a color attribute `name` pbgi baked."""
    meshes = {}
    for obj in scene.objects:
        if (obj.type == "MESH" and obj.data is not None
                and name in writeback.owned_attributes(obj.data)):
            meshes[obj.data.as_pointer()] = obj.data
    return list(meshes.values())


def baked_images(scene, name: str) -> list:
    """The images the Image Textures target writes (`<object>_<attribute_name>`) that exist,
    the active object's first."""
    objects = [o for o in scene.objects if o.type == "MESH"]
    active = bpy.context.view_layer.objects.active if bpy.context.view_layer else None
    objects.sort(key=lambda o: (o != active, o.name))
    found = []
    for obj in objects:
        image = bpy.data.images.get(f"{obj.name}_{name}")
        if image is not None and image not in found:
            found.append(image)
    return found


def _activate(meshes: list, name: str) -> None:
    for mesh in meshes:
        if mesh.library is None and name in mesh.color_attributes:
            mesh.color_attributes.active_color_name = name


def apply(context, settings) -> None:
    """Show or hide the preview as `settings.show_preview` and `settings.target` say."""
    scene = context.scene
    name = str(settings.attribute_name)
    on = bool(settings.show_preview)
    images = baked_images(scene, name) if settings.target == "IMAGE_TEXTURES" else []
    for space in spaces("VIEW_3D"):
        if on and settings.target == "VERTEX_COLORS":
            show_attribute(space.shading, _color_types, space.as_pointer())
        elif space.as_pointer() in _color_types or not on:
            hide_attribute(space.shading, _color_types, space.as_pointer())
    if on and settings.target == "VERTEX_COLORS":
        _activate(baked_meshes(scene, name), name)
    all_baked = {i.name for i in baked_images(scene, name)}
    for space in spaces("IMAGE_EDITOR"):
        if on and images:
            show_image(space, images[0], _images, space.as_pointer())
        else:
            hide_image(space, _images, space.as_pointer(), all_baked)
    for window in getattr(context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type in {"VIEW_3D", "IMAGE_EDITOR"}:
                area.tag_redraw()


def notes(context, settings) -> list[str]:
    """What the panel says under the preview toggle: where to look, or why nothing shows."""
    if not settings.show_preview:
        return []
    scene, name = context.scene, str(settings.attribute_name)
    screen_spaces = [s for a in getattr(context.screen, "areas", ()) for s in a.spaces]
    if settings.target == "IMAGE_TEXTURES":
        if not baked_images(scene, name):
            return ["No baked images yet: Bake first"]
        if not any(s.type == "IMAGE_EDITOR" for s in screen_spaces):
            return ["Open an Image Editor to see the baked image", "(materials are not changed)"]
        return ["The baked image shows in the Image Editor"]
    if not baked_meshes(scene, name):
        return [f"No '{name}' attribute baked yet: Bake first"]
    if not any(s.type == "VIEW_3D" and s.shading.type == "SOLID" for s in screen_spaces):
        return ["Switch a 3D Viewport to Solid shading to see it"]
    return ["Shown in Solid shading (Attribute color)"]


@persistent
def forget(*_args) -> None:
    """load_post handler: the remembered viewports belong to the file that was open."""
    _color_types.clear()
    _images.clear()
