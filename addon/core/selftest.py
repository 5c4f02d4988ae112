"""The per-device self-test: a tiny built-in scene baked twice on each OpenCL device.

Pure engine (numpy + pyopencl, no bpy): the add-on's preferences run it from a button and show
`SelfTestResult.line()`; a script or a test can call `run_self_test()` directly. The scene is
small enough that every kernel runs in well under a second, and `check_result` knows what a
plausible answer looks like (a floor under a white sky with a red wall standing on it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np


@dataclass
class SelfTestResult:
    """One device's self-test: `first_seconds` includes building the kernels, `seconds` is a
    second bake of the same scene (the speed)."""

    device: str
    ok: bool
    seconds: float = 0.0
    first_seconds: float = 0.0
    message: str = ""

    def line(self) -> str:
        if self.ok:
            return (f"{self.device}: ok, {1000 * self.seconds:.0f} ms "
                    f"({self.first_seconds:.1f} s with the kernel build)")
        return f"{self.device}: FAILED: {self.message}"


def self_test_scene():
    """A tiny built-in scene (no bpy data): a white floor, a red wall standing on it, a white
    sky; receivers on a 6x6 grid over the floor. Returns (SceneArrays, Receivers)."""
    from .scene import Receivers, SceneArrays

    def quad(a, b, c, d):
        return [[a, b, c], [a, c, d]]

    floor = quad((-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0))
    wall = quad((-1, 0.5, 0), (1, 0.5, 0), (1, 0.5, 1), (-1, 0.5, 1))
    vertices = np.array(floor + wall, np.float32)
    normals = np.repeat(np.array([[0, 0, 1]] * 2 + [[0, -1, 0]] * 2, np.float32)[:, None],
                        3, axis=1)
    scene = SceneArrays(
        triangle_vertices=vertices, triangle_normals=normals,
        triangle_material=np.array([0, 0, 1, 1], np.int32),
        material_albedo=np.array([[0.8, 0.8, 0.8], [0.8, 0.1, 0.1]], np.float32),
        material_emission=np.zeros((2, 3), np.float32),
        world_color=np.ones(3, np.float32), triangle_object=np.array([0, 0, 1, 1], np.int32),
        object_names=("floor", "wall"), material_names=("white", "red"))
    u = np.linspace(-0.8, 0.8, 6, dtype=np.float32)
    x, y = np.meshgrid(u, u * 0.5 - 0.4)
    position = np.stack([x.ravel(), y.ravel(), np.full(x.size, 1e-3, np.float32)], axis=1)
    count = position.shape[0]
    receivers = Receivers(position=position,
                          normal=np.tile(np.array([0, 0, 1], np.float32), (count, 1)),
                          albedo=np.full((count, 3), 0.8, np.float32))
    return scene, receivers


def check_result(rgb: np.ndarray) -> str:
    """Why a self-test result is wrong ('' when it is plausible). Under a white sky of radiance
    1 the floor receives at most about 1 direct, plus a little red light off the wall."""
    if not np.all(np.isfinite(rgb)):
        return "non-finite values"
    if rgb.min() < 0.0 or rgb.max() > 2.0 or rgb.mean() < 0.2:
        return f"implausible values (min {rgb.min():.3g}, max {rgb.max():.3g})"
    if not rgb[:, 0].mean() > 1.02 * rgb[:, 1].mean():
        return "no red light bounced off the red wall (indirect light is missing)"
    return ""


def run_self_test(devices=None) -> list[SelfTestResult]:
    """Bake `self_test_scene()` twice on each OpenCL device (`devices`: cl_runtime.DeviceInfo,
    default all found), through `addon.core.bake.bake`; never raises for a device."""
    from . import bake as core_bake
    from . import cl_runtime
    from .settings import BakeSettings

    scene, receivers = self_test_scene()
    # Two bounces and a few thousand surfels: every kernel runs, in well under a second.
    settings = BakeSettings(use_direct=True, use_indirect=True, bounces=2, surfel_budget=5000,
                            light_samples=1, world_samples=8)
    results = []
    for info in cl_runtime.list_devices() if devices is None else devices:
        label = info.label  # as the add-on's device list shows it
        times = []
        try:
            for _ in range(2):
                start = time.perf_counter()
                result = core_bake.bake(scene, receivers, settings, device=info.id)
                times.append(time.perf_counter() - start)
            why = check_result(np.asarray(result.rgb))
        except Exception as exc:  # a failing device is a result, not an error
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            results.append(SelfTestResult(label, False, message=first))
            continue
        results.append(SelfTestResult(label, not why, times[1], times[0], why))
    return results
