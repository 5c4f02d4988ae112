"""The Blender edge of pbgi: settings, operators, panel, CLI command (everything that imports
bpy). `register()` must succeed without pyopencl or any OpenCL platform: the panel then says
why no bake can run."""

from __future__ import annotations

import os

import bpy

from ..core import cl_runtime
from . import operators, panel, preferences, preview, properties

_CLI_HANDLES: list = []
_REGISTERED = False


def _cli_command(argv: list[str]) -> int:
    from . import batch

    return batch.main(argv, prog="blender -b -c pbgi_bake")


def _render_menu(self, context) -> None:
    """Render menu entries: also what makes the operators findable with F3 search."""
    self.layout.separator()
    self.layout.operator("pbgi.bake", icon="RENDER_STILL")
    self.layout.operator("pbgi.clear", icon="TRASH")


def _classes() -> tuple:
    # The preferences first: their result list type must exist before the preferences class.
    return preferences.classes + operators.classes + panel.classes


def register() -> None:
    """Register classes and `Scene.pbgi`, and the `pbgi_bake` command (`blender -c`)."""
    global _REGISTERED
    if _REGISTERED:
        return
    # Development hooks, read here so that the engine reads no environment itself.
    cl_runtime.set_default_device(os.environ.get("PBGI_DEVICE"))
    cl_runtime.set_fault_injection(os.environ.get(cl_runtime.FAULT_ENV))
    try:  # before the first OpenCL query: PoCL reads its cache folder once
        preferences.apply_kernel_cache()
    except Exception as exc:  # the cache is an optimization: never a reason not to register
        print(f"pbgi: kernel cache folder not set: {exc}")
    properties.register()
    for cls in _classes():
        bpy.utils.register_class(cls)
    if preview.forget not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(preview.forget)
    menu = getattr(bpy.types, "TOPBAR_MT_render", None)
    if menu is not None:
        menu.append(_render_menu)
    register_cli = getattr(bpy.utils, "register_cli_command", None)
    if register_cli is not None:
        try:
            _CLI_HANDLES.append(register_cli("pbgi_bake", _cli_command))
        except Exception as exc:  # e.g. registered twice by another copy of the add-on
            print(f"pbgi: could not register the 'pbgi_bake' command: {exc}")
    _REGISTERED = True


def unregister() -> None:
    """Undo `register()` in reverse order."""
    global _REGISTERED
    if not _REGISTERED:
        return
    unregister_cli = getattr(bpy.utils, "unregister_cli_command", None)
    while _CLI_HANDLES:
        handle = _CLI_HANDLES.pop()
        if unregister_cli is not None:
            unregister_cli(handle)
    menu = getattr(bpy.types, "TOPBAR_MT_render", None)
    if menu is not None:
        menu.remove(_render_menu)
    if preview.forget in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(preview.forget)
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
    properties.unregister()
    _REGISTERED = False


def is_registered() -> bool:
    """True once `register()` ran (the CLI registers the add-on only when needed)."""
    return _REGISTERED or hasattr(bpy.types.Scene, "pbgi")
