"""Add-on preferences (issue 5, item 5): default device, kernel cache folder, and the self-test
that bakes a tiny built-in scene on each OpenCL device.

From a checkout Blender keeps no preferences entry for the add-on; the `prefs` fixture adds one
for package `addon` (what the add-on's package is here) and removes it afterwards.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy  # noqa: I001  (bpy first)
import numpy as np
import pytest

import ui_stand_ins
from addon.blender import devices, preferences, state
from addon.blender.bake_scene import bake_scene
from addon.core import bake as core_bake
from addon.core import cl_runtime
from addon.core.bake import BakeResult


@pytest.fixture
def prefs(fresh_scene):
    """The add-on's preferences, with a Blender preferences entry made for the checkout."""
    addons = bpy.context.preferences.addons
    assert addons.get(preferences.ADDON_PACKAGE) is None
    entry = addons.new()
    entry.module = preferences.ADDON_PACKAGE
    old_cache = cl_runtime.kernel_cache_dir()
    try:
        yield preferences.get()
    finally:
        cl_runtime.set_kernel_cache_dir(old_cache)
        entry = addons.get(preferences.ADDON_PACKAGE)
        if entry is not None:
            addons.remove(entry)
        state.set_self_test([])


@pytest.mark.parametrize("package, root", [
    ("bl_ext.user_default.pbgi.addon.blender", "bl_ext.user_default.pbgi"),
    ("bl_ext.blender_org.pbgi.addon.blender", "bl_ext.blender_org.pbgi"),
    ("pbgi.addon.blender", "pbgi"),
    ("addon.blender", "addon"),
])
def test_addon_package_from_the_module_package(package, root):
    assert preferences.addon_package(package) == root


def test_preferences_belong_to_the_registering_package(pbgi_registered):
    import addon

    assert preferences.ADDON_PACKAGE == addon.__name__ == "addon"
    assert preferences.PBGI_AddonPreferences.bl_idname == preferences.ADDON_PACKAGE
    assert not preferences.is_extension()
    assert issubclass(preferences.PBGI_AddonPreferences, bpy.types.AddonPreferences)


def test_without_an_entry_the_defaults_apply(fresh_scene):
    assert preferences.get() is None
    assert preferences.default_device() == "AUTO"
    assert preferences.kernel_cache_dir() == preferences.default_kernel_cache()
    assert preferences.default_kernel_cache().name == "pbgi_kernel_cache"


def test_every_preference_has_a_description(prefs):
    prefs.self_test_results.add()
    for struct in (prefs, prefs.self_test_results[0]):
        for prop in struct.bl_rna.properties:
            if prop.identifier not in ("rna_type", "bl_idname", "name"):
                assert prop.description.strip(), f"{prop.identifier} has no description"
    for op in (bpy.ops.pbgi.self_test, bpy.ops.pbgi.refresh_devices):
        assert op.get_rna_type().description.strip()


def test_default_device_is_what_automatic_means(prefs, monkeypatch):
    device = cl_runtime.list_devices()[0].id
    assert [i[0] for i in preferences._default_device_items(prefs, bpy.context)] == \
        [i[0] for i in devices._DEVICE_ITEMS]
    assert preferences.device_argument("AUTO") is None
    prefs.default_device = device
    assert preferences.default_device() == device
    assert preferences.device_argument("AUTO") == device
    # A scene's explicit device wins over the preference.
    assert preferences.device_argument("Other::dev") == "Other::dev"
    # The bake itself is handed the preference's device.
    seen = []

    def fake_bake(scene, receivers, settings, *, device=None, **_kwargs):
        seen.append(device)
        return BakeResult(np.zeros((receivers.count, 3), np.float32), {"device": "fake"})

    monkeypatch.setattr(core_bake, "bake", fake_bake)
    bpy.ops.mesh.primitive_cube_add()
    bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    assert seen == [device]


def test_default_device_that_is_gone_means_every_device(prefs, monkeypatch):
    from test_device_enum import H100

    real = cl_runtime.list_devices()
    monkeypatch.setattr(cl_runtime, "list_devices", lambda: [H100, *real])
    try:
        devices.refresh_devices()
        prefs.default_device = H100.id
        assert preferences.default_device() == H100.id
    finally:
        monkeypatch.undo()
        devices.refresh_devices()
    assert preferences.default_device() == "AUTO"
    assert preferences.device_argument("AUTO") is None


def test_kernel_cache_folder_is_applied(prefs, tmp_path, monkeypatch):
    monkeypatch.delenv("POCL_CACHE_DIR", raising=False)
    folder = tmp_path / "my cache"
    prefs.kernel_cache_dir = str(folder)  # the update callback applies it
    assert preferences.kernel_cache_dir() == folder
    assert cl_runtime.kernel_cache_dir() == str(folder / "pyopencl")
    assert (folder / "pyopencl").is_dir() and (folder / "pocl").is_dir()
    assert os.environ["POCL_CACHE_DIR"] == str(folder / "pocl")
    # A user's own POCL_CACHE_DIR is left alone.
    monkeypatch.setenv("POCL_CACHE_DIR", "/elsewhere")
    preferences.apply_kernel_cache()
    assert os.environ["POCL_CACHE_DIR"] == "/elsewhere"
    # Empty: the default folder (the temporary one from a checkout; PoCL's left alone).
    prefs.kernel_cache_dir = ""
    assert cl_runtime.kernel_cache_dir() == str(preferences.default_kernel_cache() / "pyopencl")


def test_unusable_cache_folder_falls_back_to_the_drivers(prefs, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    prefs.kernel_cache_dir = str(blocker / "cache")
    assert cl_runtime.kernel_cache_dir() is None


def test_cache_folder_reaches_the_program_build(tmp_path, monkeypatch):
    """cl_runtime hands the folder to pyopencl's Program.build (its binary cache)."""
    kernels = tmp_path / "kernels"
    kernels.mkdir()
    (kernels / "tiny.cl").write_text("__kernel void tiny(__global float *x) { x[0] = 1.0f; }")
    builds = []
    real_program = cl_runtime.cl.Program

    class RecordingProgram:
        def __init__(self, context, source):
            self._program = real_program(context, source)

        def build(self, **kwargs):
            builds.append(kwargs.get("cache_dir"))
            return self._program.build(**kwargs)

    monkeypatch.setattr(cl_runtime, "KERNEL_DIR", kernels)
    monkeypatch.setattr(cl_runtime.cl, "Program", RecordingProgram)
    old = cl_runtime.kernel_cache_dir()
    try:
        cl_runtime.set_kernel_cache_dir(tmp_path / "cache")
        cl_runtime.Runtime().program("tiny.cl", {"A": 1})
        cl_runtime.set_kernel_cache_dir(None)
        cl_runtime.Runtime().program("tiny.cl", {"A": 2})
    finally:
        cl_runtime.set_kernel_cache_dir(old)
    assert builds == [str(tmp_path / "cache"), None]


def test_self_test_bakes_on_every_device(pbgi_registered):
    results = preferences.run_self_test()
    found = cl_runtime.list_devices()
    assert [r.device for r in results] == [devices.device_label(d) for d in found]
    for result in results:
        assert result.ok, result.line()
        assert result.seconds > 0 and result.first_seconds > 0
        assert "ok" in result.line() and "ms" in result.line()


def test_self_test_reports_a_failing_device(pbgi_registered, monkeypatch):
    monkeypatch.setattr(cl_runtime, "_FAULTS", "launch")
    results = preferences.run_self_test()
    assert results and not any(r.ok for r in results)
    assert all("injected" in r.message and "FAILED" in r.line() for r in results)

    def wrong(scene, receivers, settings, **_kwargs):
        return BakeResult(np.full((receivers.count, 3), np.nan, np.float32), {})

    monkeypatch.setattr(cl_runtime, "_FAULTS", "")
    monkeypatch.setattr(core_bake, "bake", wrong)
    assert all(not r.ok and "non-finite" in r.message for r in preferences.run_self_test())


def _scene_state():
    data = {kind: sorted(getattr(bpy.data, kind).keys())
            for kind in ("objects", "meshes", "images", "materials", "scenes", "worlds")}
    data["attributes"] = {m.name: sorted(a.name for a in m.attributes) for m in bpy.data.meshes}
    return data


def test_self_test_operator_stores_results_and_changes_no_scene(prefs):
    bpy.ops.mesh.primitive_cube_add()
    before = _scene_state()
    assert bpy.ops.pbgi.self_test() == {"FINISHED"}
    assert _scene_state() == before
    stored = list(prefs.self_test_results)
    assert len(stored) == len(cl_runtime.list_devices()) == len(state.self_test())
    assert all(item.ok and item.seconds > 0 and item.device for item in stored)
    assert bpy.ops.pbgi.self_test() == {"FINISHED"}
    assert len(prefs.self_test_results) == len(stored)  # replaced, not appended


def test_self_test_without_devices_is_an_error(prefs, monkeypatch):
    monkeypatch.setattr(cl_runtime, "_all_devices", lambda: [])
    try:
        with pytest.raises(RuntimeError, match="No OpenCL device"):
            bpy.ops.pbgi.self_test()
    finally:
        monkeypatch.undo()
        devices.refresh_devices()


@pytest.mark.parametrize("with_results", [False, True])
@pytest.mark.parametrize("cache", ["", "/some/folder"])
def test_preferences_draw(prefs, with_results, cache):
    if with_results:
        ok = prefs.self_test_results.add()
        ok.device, ok.ok, ok.seconds, ok.first_seconds = "dev A", True, 0.01, 1.0
        bad = prefs.self_test_results.add()
        bad.device, bad.ok, bad.message = "dev B", False, "gone"
    log, labels = [], []
    ui_stand_ins.draw(preferences.PBGI_AddonPreferences, bpy.context, log, labels,
                      default_device=prefs.default_device, kernel_cache_dir=cache,
                      self_test_results=prefs.self_test_results)
    assert log[:2] == ["default_device", "kernel_cache_dir"]
    assert "pbgi.self_test" in log and "pbgi.refresh_devices" in log
    assert any("pbgi_kernel_cache" in text for text in labels) == (cache == "")
    assert any("dev A: 10 ms" in t for t in labels) == with_results
    assert any("dev B: failed: gone" in t for t in labels) == with_results


def test_refresh_devices_operator(pbgi_registered):
    assert bpy.ops.pbgi.refresh_devices() == {"FINISHED"}
    assert len(devices._DEVICE_ITEMS) == 1 + len(cl_runtime.list_devices())


# -- the installed extension -------------------------------------------------------------------

EXTENSION_SCRIPT = r"""
import json, sys
import bpy

zip_path = sys.argv[1]
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                         enable_on_install=True)
MODULE = "bl_ext.user_default.pbgi"
prefs = bpy.context.preferences.addons[MODULE].preferences
mod = sys.modules[MODULE + ".addon.blender.preferences"]
cl_runtime = sys.modules[MODULE + ".addon.core.cl_runtime"]
out = {
    "idname": type(prefs).bl_idname,
    "package": mod.ADDON_PACKAGE,
    "cache": str(mod.kernel_cache_dir()),
    "user_dir": bpy.utils.extension_path_user(MODULE),
    "runtime_cache": cl_runtime.kernel_cache_dir(),
    "self_test": sorted(bpy.ops.pbgi.self_test()),
    "results": [(r.device, r.ok) for r in prefs.self_test_results],
}
print("PBGI_PREFS " + json.dumps(out))
"""


def test_installed_extension_has_its_preferences(tmp_path):
    """Installed as an extension, the preferences are the package's (`bl_ext.user_default.
    pbgi`), the kernel cache is in the extension's user folder, and the self-test runs."""
    import json
    import subprocess
    import sys

    from test_extension_zip import THIS_PLATFORM, build_zips, stage_source

    zips = build_zips(stage_source(tmp_path, with_wheels=False), tmp_path / "dist")
    if THIS_PLATFORM not in zips:
        pytest.skip(f"no zip for this platform ({THIS_PLATFORM})")
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(tmp_path / "user"),
           "XDG_CACHE_HOME": str(tmp_path / "cache")}
    env.pop("PYTHONPATH", None)
    env.pop("POCL_CACHE_DIR", None)
    proc = subprocess.run([sys.executable, "-c", EXTENSION_SCRIPT, str(zips[THIS_PLATFORM])],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("PBGI_PREFS ")]
    assert proc.returncode == 0 and lines, proc.stdout + proc.stderr
    seen = json.loads(lines[-1][len("PBGI_PREFS "):])
    assert seen["idname"] == seen["package"] == "bl_ext.user_default.pbgi"
    cache, user_dir = Path(seen["cache"]), Path(seen["user_dir"])
    assert cache == user_dir / "kernel_cache" and cache.is_dir()
    assert str(tmp_path / "user") in seen["user_dir"]
    assert seen["runtime_cache"] == str(cache / "pyopencl")
    assert seen["self_test"] == ["FINISHED"]
    assert seen["results"] and all(ok for _, ok in seen["results"]), seen["results"]
    assert (cache / "pocl").is_dir()
