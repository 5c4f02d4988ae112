"""Pre-flight checks of the Bake button: why a bake cannot start, said before it starts.

`bake_problem()` runs in `PBGI_OT_bake.poll()` (on every redraw of the panel), so it reads only
original data: objects, their flags, mesh UV maps and face counts; no depsgraph evaluation. It
is conservative: it reports only what is certainly a problem, and `prepare_bake` still checks
everything on the evaluated scene (faces made by modifiers, for instance).
"""

from __future__ import annotations

import threading

from . import devices, state
from .visibility import render_visible_collections


def bake_targets(view_layer, selected_only: bool) -> list:
    """The mesh objects a bake would write to, as far as the original data tells: meshes of
    `view_layer` that render, show in the viewport, have faces (or modifiers that may make
    some) and, with `selected_only`, are selected."""
    visible = render_visible_collections(view_layer)
    found = []
    for obj in view_layer.objects:
        if obj.type != "MESH" or obj.data is None or obj.hide_render:
            continue
        if not obj.visible_get(view_layer=view_layer):
            continue
        if not any(c.name_full in visible for c in obj.users_collection):
            continue
        if selected_only and not obj.select_get(view_layer=view_layer):
            continue
        if len(obj.data.polygons) == 0 and len(obj.modifiers) == 0:
            continue
        found.append(obj)
    return found


def _names(objects: list) -> str:
    """'A' or 'A' (and 3 more)."""
    return _quoted([o.name for o in objects])


def _quoted(names: list[str]) -> str:
    more = f" (and {len(names) - 1} more)" if len(names) > 1 else ""
    return f"'{names[0]}'{more}"


# The texts of the preconditions that both poll() and the bake check (`prepare_bake`), so the
# Bake button's tooltip and a failed bake say the same thing.
def nothing_to_bake(selected_only: bool, why: list[str] | None = None) -> str:
    """No object to bake; `why`: what the bake learned about the objects it left out."""
    what = "selected " if selected_only else ""
    reasons = ""
    if why:
        reasons = f" ({'; '.join(why[:4])}{'; ...' if len(why) > 4 else ''})"
    fix = ("Select the meshes to bake, or turn off Selected Only (Output panel)"
           if selected_only else "Add a mesh object with faces (objects hidden from render "
           "or in the viewport do not count)")
    return f"Nothing to bake: no {what}visible mesh objects with faces{reasons}. {fix}"


def edit_mode(names: list[str]) -> str:
    """Objects in Edit Mode (their mesh data is not up to date)."""
    return f"Object {_quoted(names)} is in Edit Mode; switch to Object Mode before baking"


def uv_problem(objects: list, uv_layer: str) -> str | None:
    """The Image Textures target bakes into a UV map: a message with the fix when no object of
    `objects` has one (or the one the UV Map setting names). Objects without one while others
    have it are not a reason to refuse: the bake leaves them out and its report names them."""
    if uv_layer:
        missing = [o for o in objects if uv_layer not in o.data.uv_layers]
        if missing and len(missing) == len(objects):
            return (f"Object {_names(missing)} has no UV map named '{uv_layer}' (UV Map "
                    f"setting): add that UV map, or clear UV Map to bake into each object's "
                    f"active one")
        return None
    missing = [o for o in objects if len(o.data.uv_layers) == 0]
    if missing and len(missing) == len(objects):
        return (f"Object {_names(missing)} has no UV map, and the Image Textures target bakes "
                f"into one: add a UV map (UV > Unwrap in Edit Mode, or Object Data > UV Maps), "
                f"or set Target to Color Attribute")
    return None


def bake_problem(scene, view_layer) -> str | None:
    """Why `scene` cannot be baked now, as a message that names the object or setting and the
    fix; None when nothing is known to stop the bake."""
    if threading.current_thread() is not threading.main_thread():
        # Two bakes from two threads crashed Blender inside its dependency graph.
        return ("pbgi bakes only on Blender's main thread; from a script's own thread, hand "
                "the bake to the main thread (bpy.app.timers.register)")
    if scene is None or not hasattr(scene, "pbgi"):
        return "No scene with pbgi settings"
    if state.running_bake() is not None:
        return "A pbgi bake is running: wait for it to finish, or press Esc to cancel it"
    problem = devices.opencl_problem()
    if problem:
        return problem
    if view_layer is None:
        return None
    settings = scene.pbgi
    targets = bake_targets(view_layer, bool(settings.selected_only))
    if not targets:
        return nothing_to_bake(bool(settings.selected_only))
    editing = [o.name for o in targets if o.mode == "EDIT"]
    if editing:
        return edit_mode(editing)
    if not str(settings.attribute_name).strip():
        return "The Attribute name is empty (Output panel): enter a name, e.g. PBGI"
    if settings.target == "IMAGE_TEXTURES" and not settings.create_lightmap_uvs:
        # (with Create Lightmap UVs, objects without the UV map get pbgi's own)
        return uv_problem(targets, str(settings.uv_layer))
    return None
