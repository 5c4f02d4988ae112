"""Device faults (issue 6, item 3), injected with PBGI_FAULT: each is a clear DeviceError that
names the device and the step; with device AUTO every device is tried before giving up."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.bake import bake
from addon.core.cl_runtime import FAULT_ENV, Runtime
from addon.core.errors import DeviceError
from addon.core.scene import Receivers
from addon.core.settings import BakeSettings
from geometry import inward_box, make_scene


@pytest.fixture(scope="module")
def box():
    scene = make_scene([(inward_box(1.0, 3), (0.5,) * 3, (1, 1, 1))])
    tv = scene.triangle_vertices
    n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return scene, Receivers(tv.mean(axis=1), n, np.full((len(tv), 3), 0.5))


@pytest.mark.parametrize("fault,message", [("build", "Building kernels/"),
                                           ("alloc", "Could not allocate"),
                                           ("launch", "kernel failed")])
def test_injected_faults_are_clear_errors(runtime, box, monkeypatch, fault, message):
    scene, rec = box
    monkeypatch.setenv(FAULT_ENV, f"{fault}:{runtime.info.id}")
    fresh = Runtime(runtime.info.id)  # no programs cached yet, so a build really happens
    with pytest.raises(DeviceError, match=message) as info:
        bake(scene, rec, BakeSettings(surfel_budget=500), runtime=fresh)
    assert runtime.info.name in str(info.value)


def test_auto_gives_up_only_after_every_device(runtime, box, monkeypatch):
    scene, rec = box
    monkeypatch.setenv(FAULT_ENV, "alloc")  # every device
    with pytest.raises(DeviceError, match="Every OpenCL device failed") as info:
        bake(scene, rec, BakeSettings(surfel_budget=500))
    assert runtime.info.name in str(info.value)
    monkeypatch.delenv(FAULT_ENV)
    assert bake(scene, rec, BakeSettings(surfel_budget=500)).rgb.shape == (rec.count, 3)
