"""Device faults (issue 6, item 3), injected with PBGI_FAULT: each is a clear DeviceError that
names the device and the step; with device AUTO every device is tried before giving up. No
OpenCL platform at all is a real loader with no vendors, in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.core import cl_runtime
from addon.core.bake import bake
from addon.core.cl_runtime import Runtime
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
                                           ("copy", "Copying .* host->device failed"),
                                           ("launch", "kernel failed")])
def test_injected_faults_are_clear_errors(runtime, box, monkeypatch, fault, message):
    scene, rec = box
    monkeypatch.setattr(cl_runtime, "_FAULTS", f"{fault}:{runtime.info.id}")
    fresh = Runtime(runtime.info.id)  # no programs cached yet, so a build really happens
    with pytest.raises(DeviceError, match=message) as info:
        bake(scene, rec, BakeSettings(surfel_budget=500), runtime=fresh)
    assert runtime.info.name in str(info.value)


def test_auto_gives_up_only_after_every_device(runtime, box, monkeypatch):
    scene, rec = box
    monkeypatch.setattr(cl_runtime, "_FAULTS", "alloc")  # every device
    with pytest.raises(DeviceError, match="Every OpenCL device failed") as info:
        bake(scene, rec, BakeSettings(surfel_budget=500))
    assert runtime.info.name in str(info.value)
    monkeypatch.setattr(cl_runtime, "_FAULTS", "")
    assert bake(scene, rec, BakeSettings(surfel_budget=500)).rgb.shape == (rec.count, 3)


REPO = Path(__file__).resolve().parents[2]
NO_PLATFORM_SCRIPT = """
import json
import numpy as np
from addon.core.bake import bake
from addon.core.cl_runtime import get_runtime, list_devices
from addon.core.errors import DeviceError
from addon.core.scene import Receivers
from geometry import inward_box, make_scene

scene = make_scene([(inward_box(1.0, 2), (0.5,) * 3, (1, 1, 1))])
tv = scene.triangle_vertices
rec = Receivers(tv.mean(axis=1), np.tile(np.float32([0, 0, 1]), (len(tv), 1)),
                np.full((len(tv), 3), 0.5, np.float32))
out = {"devices": [d.id for d in list_devices()]}
for name, call in (("runtime", lambda: get_runtime(None)), ("bake", lambda: bake(scene, rec))):
    try:
        call()
        out[name] = "no error"
    except DeviceError as exc:
        out[name] = str(exc)
print(json.dumps(out))
"""


@pytest.mark.parametrize("vendors", ["missing_folder", "empty.icd"])
def test_no_opencl_platform_is_a_clear_error(tmp_path, vendors):
    """The ICD loader pointed at vendors that do not exist (a missing folder, an empty .icd
    file): no platform, so `list_devices()` is empty and a runtime or an AUTO bake raises the
    clear "No OpenCL device found" error; the process exits normally.

    A subprocess, because the loader reads its variables once per process. (pyopencl's bundled
    ocl-icd falls back to its own PoCL for an existing but empty vendors folder, and an empty
    OCL_ICD_FILENAMES crashes it at exit, so neither simulates "no platform".)"""
    (tmp_path / "empty.icd").write_text("")
    env = {k: v for k, v in os.environ.items()
           if k not in ("OCL_ICD_FILENAMES", "PBGI_DEVICE", "PBGI_FAULT")}
    env["OCL_ICD_VENDORS"] = str(tmp_path / vendors)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(Path(__file__).parent)])
    proc = subprocess.run([sys.executable, "-c", NO_PLATFORM_SCRIPT], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == []
    for step in ("runtime", "bake"):
        assert out[step].startswith("No OpenCL device found"), out
        assert "pocl-binary-distribution" in out[step]


@pytest.mark.parametrize("kernel", ["direct_light", "back_face_fraction", "gather"])
def test_a_launch_failure_in_any_kernel_is_a_device_error(runtime, box, monkeypatch, kernel):
    """Every kernel launches through Runtime.launch: a failure in any one of them (the direct
    light's escaped as 'unexpected error' before) is a DeviceError naming the kernel and the
    device, and AUTO tries the other devices before giving up."""
    scene, rec = box
    monkeypatch.setattr(cl_runtime, "_FAULTS", f"launch-{kernel}")
    settings = BakeSettings(surfel_budget=500)
    with pytest.raises(DeviceError, match=f"The {kernel} kernel failed") as info:
        bake(scene, rec, settings, runtime=Runtime(runtime.info.id))
    assert runtime.info.name in str(info.value)
    with pytest.raises(DeviceError, match="Every OpenCL device failed"):
        bake(scene, rec, settings)
