"""The `device` enum (issue 5, item 4): AUTO plus one entry per OpenCL device showing name,
platform and global memory; identifiers are the engine's device ids, and the number Blender
stores for each is stable, so a saved choice survives a change of the device list."""

from __future__ import annotations

import bpy  # noqa: I001  (bpy first)
import pytest

from addon.blender import devices, preferences
from addon.core import cl_runtime
from addon.core.cl_runtime import DeviceInfo

H100 = DeviceInfo(id="NVIDIA_CUDA::NVIDIA_H100_80GB_HBM3", name="NVIDIA H100 80GB HBM3",
                  platform="NVIDIA CUDA", global_mem_bytes=80 * 2**30,
                  max_alloc_bytes=20 * 2**30, compute_units=132, is_gpu=True)
SMALL = DeviceInfo(id="Intel::UHD", name="Intel UHD", platform="Intel OpenCL",
                   global_mem_bytes=int(1.5 * 2**30), max_alloc_bytes=2**29,
                   compute_units=24, is_gpu=True)


def test_labels_show_name_platform_and_memory():
    items = devices.device_items([H100, SMALL])
    assert items[0][0] == "AUTO" and items[0][4] == 0
    assert [i[0] for i in items[1:]] == [H100.id, SMALL.id]
    assert items[1][1] == "NVIDIA H100 80GB HBM3 (NVIDIA CUDA, 80.0 GiB)"
    assert items[2][1] == "Intel UHD (Intel OpenCL, 1.5 GiB)"
    assert items[1][1] == H100.label  # one way to write a device everywhere (bake reports)
    assert "132 compute units" in items[1][2] and "GPU" in items[1][2]
    assert all(item[2].strip() for item in items)  # every entry has a tooltip


def test_numbers_do_not_depend_on_the_order():
    one = {i[0]: i[4] for i in devices.device_items([H100, SMALL])}
    two = {i[0]: i[4] for i in devices.device_items([SMALL, H100])}
    assert one == two and len(set(one.values())) == 3
    assert devices.device_number("x", {devices.device_number("x")}) != \
        devices.device_number("x")


def test_real_devices_are_listed(pbgi_registered):
    items = devices.refresh_devices()
    real = cl_runtime.list_devices()
    assert [i[0] for i in items] == ["AUTO"] + [d.id for d in real]
    for item, info in zip(items[1:], real, strict=True):
        assert info.name in item[1] and info.platform in item[1] and "GiB)" in item[1]


def test_saved_choice_survives_a_new_device_list(pbgi_registered, monkeypatch):
    """A device appearing before the chosen one (a GPU driver installed) must not change the
    choice: Blender stores the item's number, so numbers must not be list positions."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    settings = bpy.context.scene.pbgi
    real = cl_runtime.list_devices()
    chosen = real[0].id
    settings.device = chosen
    monkeypatch.setattr(cl_runtime, "list_devices", lambda: [H100, *real])
    try:
        devices.refresh_devices()
        assert settings.device == chosen
        assert preferences.device_argument(settings.device) == chosen
        settings.device = H100.id
        assert preferences.device_argument(settings.device) == H100.id
    finally:
        monkeypatch.undo()
        devices.refresh_devices()
    # The H100 is gone: the enum reads as no valid entry, and the bake falls back to AUTO.
    assert settings.device in ("", "AUTO")
    assert preferences.device_argument(settings.device) is None


@pytest.mark.parametrize("stored", ["AUTO", ""])
def test_auto_is_every_device_without_preferences(pbgi_registered, stored):
    assert preferences.device_argument(stored) is None
