"""The non-blocking bake (issue 5, item 2): the job thread (start, progress, cancel, error,
finish) and the operator's modal() driven with synthetic timer and Esc events."""

from __future__ import annotations

import types

import bpy  # noqa: I001  (bpy first)
import numpy as np
import pytest

from addon.blender.bake_scene import finish_bake, prepare_bake
from addon.blender.bake_thread import BakeThread
from addon.blender.operators import PBGI_OT_bake
from addon.core.errors import BakeCancelled, DeviceError
from readback import attribute_rgba


def _scene():
    bpy.ops.mesh.primitive_plane_add(size=4.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))
    bpy.ops.object.light_add(type="POINT", location=(1.0, -1.0, 3.0))
    bpy.context.object.data.energy = 500.0
    return [o for o in bpy.context.scene.objects if o.type == "MESH"]


def _job():
    return prepare_bake(bpy.context.scene, bpy.context.evaluated_depsgraph_get())


def _attributes():
    return {o.name: sorted(a.name for a in o.data.attributes)
            for o in bpy.context.scene.objects if o.type == "MESH"}


def test_thread_runs_the_bake_and_reports_progress(fresh_scene):
    meshes = _scene()
    seen = []
    thread = BakeThread(_job())
    original = thread._progress
    thread._progress = lambda stage, f: (seen.append(f), original(stage, f))
    thread.start()
    assert thread.wait(120) and thread.error is None and thread.done
    assert seen == sorted(seen) and seen[-1] == 1.0
    assert "%" in thread.status_text() and thread.elapsed > 0
    finish_bake(thread.job)
    assert all("PBGI" in o.data.color_attributes for o in meshes)


def test_cancel_before_and_during_the_bake(fresh_scene):
    _scene()
    before = _attributes()
    thread = BakeThread(_job())
    thread.cancel()
    thread.start()
    assert thread.wait(60) and isinstance(thread.error, BakeCancelled)
    thread = BakeThread(_job())
    original = thread._progress

    def cancel_on_first_progress(stage, f):
        original(stage, f)
        thread.cancel()

    thread._progress = cancel_on_first_progress
    thread.start()
    assert thread.wait(60) and isinstance(thread.error, BakeCancelled)
    assert _attributes() == before  # nothing was written


def test_engine_error_reaches_the_main_thread(fresh_scene, monkeypatch):
    _scene()
    import addon.core.bake as core_bake

    def broken(*args, **kwargs):
        raise DeviceError("simulated device loss")

    monkeypatch.setattr(core_bake, "bake", broken)
    thread = BakeThread(_job()).start()
    assert thread.wait(60) and isinstance(thread.error, DeviceError)


class _Event:
    def __init__(self, kind):
        self.type = kind


def _operator(thread, reports):
    """Stand-in for the running operator: its state plus the real methods bound to it."""
    op = types.SimpleNamespace(_thread=thread, _timer=None,
                               report=lambda kind, msg: reports.append((kind, msg)))
    op._end = lambda context: PBGI_OT_bake._end(op, context)
    op._failed = lambda exc: PBGI_OT_bake._failed(op, exc)
    return op


def test_modal_finishes_on_timer_events(fresh_scene):
    meshes = _scene()
    reports = []
    op = _operator(BakeThread(_job()).start(), reports)
    result = {"PASS_THROUGH"}
    for _ in range(1200):  # up to two minutes of 0.1 s timer events
        result = PBGI_OT_bake.modal(op, bpy.context, _Event("TIMER"))
        if result != {"PASS_THROUGH"}:
            break
        op._thread.wait(0.1)
    assert result == {"FINISHED"}
    assert all("PBGI" in o.data.color_attributes for o in meshes)
    assert any("baked" in msg for _, msg in reports)
    # Other events pass through untouched while a bake runs.
    op = _operator(BakeThread(_job()), reports)
    assert PBGI_OT_bake.modal(op, bpy.context, _Event("MOUSEMOVE")) == {"PASS_THROUGH"}


def test_modal_escape_cancels_and_changes_nothing(fresh_scene):
    _scene()
    before = _attributes()
    reports = []
    thread = BakeThread(_job()).start()
    op = _operator(thread, reports)
    assert PBGI_OT_bake.modal(op, bpy.context, _Event("ESC")) == {"CANCELLED"}
    assert thread.cancelled
    thread.wait(60)
    assert _attributes() == before
    assert any("cancelled" in msg for _, msg in reports)


def test_invoke_without_a_window_bakes_synchronously(fresh_scene):
    meshes = _scene()
    assert bpy.ops.pbgi.bake("INVOKE_DEFAULT") == {"FINISHED"}
    values = attribute_rgba(meshes[0].data.color_attributes["PBGI"])
    assert np.all(np.isfinite(values))


@pytest.mark.parametrize("fraction,expected", [(0.0, None), (0.5, 1.0), (0.25, 3.0)])
def test_time_left_estimate(fraction, expected):
    class OneSecondIn(BakeThread):
        elapsed = 1.0

    thread = OneSecondIn.__new__(OneSecondIn)
    thread.fraction = fraction
    assert thread.seconds_left() == expected


def _uv_scene():
    meshes = _scene()
    for obj in meshes:
        bpy.context.view_layer.objects.active = obj
        obj.data.uv_layers.new(name="UVMap")
    bpy.context.scene.pbgi.target = "IMAGE_TEXTURES"
    bpy.context.scene.pbgi.image_size = 64
    return meshes


def test_uv_rasterization_runs_on_the_bake_thread(fresh_scene, monkeypatch, tmp_path):
    """The Bake button's main-thread part does not rasterize UVs (seconds for big images,
    which froze Blender); the worker thread does, and Esc cancels it inside."""
    import threading

    import addon.blender.bake_scene as bake_scene

    _uv_scene()
    calls = []
    real = bake_scene.rasterize_uv_on

    def spy(rt, uv, size, cancel=None):
        calls.append(threading.current_thread().name)
        return real(rt, uv, size, cancel=cancel)

    monkeypatch.setattr(bake_scene, "rasterize_uv_on", spy)
    job = prepare_bake(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                       image_folder=str(tmp_path))
    assert calls == [] and job.receivers is None
    thread = BakeThread(job).start()
    assert thread.wait(120) and thread.error is None
    assert calls and set(calls) == {"pbgi-bake"}
    assert job.receivers.count == sum(sl.stop - sl.start for sl in job.slices) > 0

    images_before = sorted(i.name for i in bpy.data.images)
    asked = []

    def cancel_inside():  # False at the first object's check, True inside rasterization
        asked.append(1)
        return len(asked) > 1

    job = prepare_bake(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                       image_folder=str(tmp_path))
    with pytest.raises(BakeCancelled):
        bake_scene.build_receivers(job, cancel=cancel_inside)
    assert len(calls) == 3  # cancelled inside the third rasterization (the first object)
    assert sorted(i.name for i in bpy.data.images) == images_before
    assert list(tmp_path.iterdir()) == []
