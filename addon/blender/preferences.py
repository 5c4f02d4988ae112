"""Add-on preferences: the default device, the kernel cache folder, and a per-device self-test.

The preferences belong to the add-on's root package (`ADDON_PACKAGE`): `bl_ext.<repo>.pbgi`
when installed as an extension, `addon` when registered from a checkout (tests, `python -m
addon.cli`). There Blender keeps no entry for the add-on, so `get()` returns None and every
reader falls back to the defaults: Automatic device, a kernel cache in the temporary folder.

Meaning of the default device: a scene whose Device is Automatic bakes on the preferences'
default device (when that device exists on this machine), so a .blend made elsewhere uses
this machine's choice; when the default is Automatic too, every device is tried, best first.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    StringProperty,
)

from ..core.selftest import run_self_test
from . import devices, state


def addon_package(blender_package: str) -> str:
    """The add-on's root package, from the package of `addon.blender` as Python names it:
    'bl_ext.user_default.pbgi.addon.blender' -> 'bl_ext.user_default.pbgi' (the extension; its
    root `__init__.py` forwards to `addon`), 'addon.blender' -> 'addon' (a checkout)."""
    suffix = ".addon.blender"
    if blender_package.endswith(suffix):
        return blender_package[: -len(suffix)]
    return blender_package.rpartition(".")[0] or blender_package


ADDON_PACKAGE: str = addon_package(__package__)
"""The package Blender enables, and so the preferences' `bl_idname`."""


def is_extension() -> bool:
    """True when pbgi runs as an installed extension (it has a user folder then)."""
    return ADDON_PACKAGE.startswith("bl_ext.")


def get(context=None):
    """The add-on's preferences, or None when Blender has no entry for the add-on (registered
    from a checkout)."""
    prefs = (context or bpy.context).preferences
    entry = prefs.addons.get(ADDON_PACKAGE) if prefs is not None else None
    return entry.preferences if entry is not None else None


# Default device -------------------------------------------------------------------------------
_PREF_ITEMS: list = []
_RETIRED: list = []  # Blender may still point at the strings of replaced items (properties.py)


def _default_device_items(_self, _context):
    found = devices.current_items()
    if [i[0] for i in _PREF_ITEMS[1:]] != [i[0] for i in found[1:]] or not _PREF_ITEMS:
        _RETIRED.extend(_PREF_ITEMS)
        auto = ("AUTO", "Automatic", "The best device: a GPU first, the CPU (PoCL) last, the "
                "next one when one fails", "", 0)
        _PREF_ITEMS[:] = [auto, *found[1:]]
    return _PREF_ITEMS


def default_device(context=None) -> str:
    """The preferences' default device id when it names a device found here, else "AUTO"."""
    prefs = get(context)
    if prefs is None:
        return "AUTO"
    device = prefs.default_device or "AUTO"
    known = {item[0] for item in devices.current_items()}
    return device if device in known else "AUTO"


# Kernel cache ---------------------------------------------------------------------------------
def default_kernel_cache() -> Path:
    """The extension's user folder `kernel_cache` when installed as an extension; else a
    folder in the temporary directory."""
    if is_extension():
        try:
            return Path(bpy.utils.extension_path_user(ADDON_PACKAGE, path="kernel_cache",
                                                      create=True))
        except (ValueError, OSError):
            pass
    return Path(tempfile.gettempdir()) / "pbgi_kernel_cache"


def kernel_cache_dir(context=None) -> Path:
    """The folder compiled kernels are kept in: the preference, or `default_kernel_cache()`."""
    prefs = get(context)
    chosen = str(prefs.kernel_cache_dir).strip() if prefs is not None else ""
    return Path(bpy.path.abspath(chosen)) if chosen else default_kernel_cache()


def apply_kernel_cache(context=None) -> Path | None:
    """Point the kernel caches at `kernel_cache_dir()`: pyopencl's (`pyopencl/`, through
    `cl_runtime.set_kernel_cache_dir`), and for the installed extension or a chosen folder also
    PoCL's (`pocl/`, the POCL_CACHE_DIR variable, unless set already; PoCL reads it once, so a
    change applies after a restart). Never raises: a folder that cannot be made leaves the
    drivers' own defaults."""
    from ..core import cl_runtime

    prefs = get(context)
    chosen = prefs is not None and bool(str(prefs.kernel_cache_dir).strip())
    folder = kernel_cache_dir(context)
    try:
        (folder / "pyopencl").mkdir(parents=True, exist_ok=True)
        (folder / "pocl").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"pbgi: kernel cache folder {folder} is unusable ({exc}); using the defaults")
        cl_runtime.set_kernel_cache_dir(None)
        return None
    cl_runtime.set_kernel_cache_dir(folder / "pyopencl")
    if is_extension() or chosen:
        os.environ.setdefault("POCL_CACHE_DIR", str(folder / "pocl"))
    return folder


def _cache_update(_self, context) -> None:
    apply_kernel_cache(context)


class PBGI_SelfTestResult(bpy.types.PropertyGroup):
    """One line of the last self-test, kept in the preferences for display."""

    device: StringProperty(name="Device", description="The OpenCL device tested")
    ok: BoolProperty(name="OK", description="Whether the device baked the test scene "
                                             "correctly")
    seconds: FloatProperty(name="Seconds", description="Time of the second bake of the test "
                                                        "scene (kernels already built)")
    first_seconds: FloatProperty(name="First Seconds", description="Time of the first bake, "
                                                                    "kernel build included")
    message: StringProperty(name="Message", description="Why the device failed")


class PBGI_AddonPreferences(bpy.types.AddonPreferences):
    """pbgi's add-on preferences (see the module docstring)."""

    bl_idname = ADDON_PACKAGE

    default_device: EnumProperty(
        name="Default Device",
        description="The OpenCL device of scenes whose Device is Automatic; Automatic here "
                    "tries every device, a GPU first",
        items=_default_device_items,
    )
    kernel_cache_dir: StringProperty(
        name="Kernel Cache",
        description="Folder for compiled OpenCL kernels, so later sessions skip the build; "
                    "empty means the extension's own user folder",
        subtype="DIR_PATH", default="", update=_cache_update,
    )
    self_test_results: CollectionProperty(
        type=PBGI_SelfTestResult, name="Self-Test Results",
        description="The last self-test's result per device")

    def draw(self, context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(self, "default_device")
        layout.prop(self, "kernel_cache_dir")
        if not str(self.kernel_cache_dir).strip():
            layout.label(text=f"Using {default_kernel_cache()}")
        problem = devices.opencl_problem()
        if problem:
            layout.label(text=problem, icon="ERROR")
        row = layout.row()
        row.operator("pbgi.self_test", icon="PLAY")
        row.operator("pbgi.refresh_devices", icon="FILE_REFRESH")
        draw_self_test(layout, list(self.self_test_results))


def draw_self_test(layout, results) -> None:
    """The self-test results (`PBGI_SelfTestResult` or `SelfTestResult`), one line each."""
    if not results:
        return
    col = layout.column(align=True)
    for item in results:
        if item.ok:
            col.label(text=f"{item.device}: {1000 * item.seconds:.0f} ms "
                           f"({item.first_seconds:.1f} s with the kernel build)",
                      icon="CHECKMARK")
        else:
            col.label(text=f"{item.device}: failed: {item.message}", icon="ERROR")


class PBGI_OT_self_test(bpy.types.Operator):
    """Bake a tiny built-in scene on each OpenCL device and report ok or failed and the time
    (the scene is not changed)"""

    bl_idname = "pbgi.self_test"
    bl_label = "Run Self-Test"
    bl_options = {"REGISTER", "INTERNAL"}

    @classmethod
    def poll(cls, context) -> bool:
        if state.running_bake() is not None:
            cls.poll_message_set("A pbgi bake is running; run the self-test after it")
            return False
        return True

    def execute(self, context):
        apply_kernel_cache(context)
        devices.refresh_devices()
        results = run_self_test()
        state.set_self_test(results)
        prefs = get(context)
        if prefs is not None:
            prefs.self_test_results.clear()
            for result in results:
                item = prefs.self_test_results.add()
                item.device, item.ok, item.message = result.device, result.ok, result.message
                item.seconds, item.first_seconds = result.seconds, result.first_seconds
        if not results:
            self.report({"ERROR"}, f"pbgi: {devices.opencl_problem() or 'no OpenCL device'}")
            return {"CANCELLED"}
        for result in results:
            self.report({"INFO"} if result.ok else {"WARNING"}, f"pbgi self-test: {result.line()}")
        return {"FINISHED"}


class PBGI_OT_refresh_devices(bpy.types.Operator):
    """Look for OpenCL devices again (after installing or updating a driver)"""

    bl_idname = "pbgi.refresh_devices"
    bl_label = "Refresh Devices"
    bl_options = {"REGISTER", "INTERNAL"}

    def execute(self, context):
        items = devices.refresh_devices()
        self.report({"INFO"}, f"pbgi: {len(items) - 1} OpenCL device(s) found")
        return {"FINISHED"}


classes = (PBGI_SelfTestResult, PBGI_AddonPreferences, PBGI_OT_self_test,
           PBGI_OT_refresh_devices)


def device_argument(device: str) -> str | None:
    """The engine's `device` argument for the Device setting (`OutputSettings.device`): None
    for AUTO (every device, best first). AUTO means the preferences' default device when that
    names a device present here."""
    device = device or "AUTO"
    if device == "AUTO":
        device = default_device()
    return None if device == "AUTO" else str(device)
