"""Fixtures for kernel tests: one `Runtime` per OpenCL device found (PoCL on CI)."""

from __future__ import annotations

import pytest

from addon.core.cl_runtime import get_runtime, list_devices

_DEVICE_IDS = [info.id for info in list_devices()]


@pytest.fixture(scope="session", params=_DEVICE_IDS or [None], ids=_DEVICE_IDS or ["none"])
def runtime(request):
    """A shared `Runtime` on each device in turn; skips when there is no OpenCL device."""
    if request.param is None:
        pytest.skip("no OpenCL device")
    return get_runtime(request.param)
