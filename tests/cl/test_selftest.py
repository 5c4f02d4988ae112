"""The per-device self-test (addon/core/selftest.py) on the engine, no bpy: its scene bakes to
what `check_result` accepts on every device, and the check rejects what is wrong."""

from __future__ import annotations

import numpy as np

from addon.core import bake as core_bake
from addon.core import selftest
from addon.core.settings import BakeSettings


def test_self_test_scene_is_plausible_on_the_engine(runtime):
    """The check's thresholds hold for the real result: values near 1 under the white sky,
    red light off the wall."""
    scene, receivers = selftest.self_test_scene()
    rgb = core_bake.bake(scene, receivers, BakeSettings(use_direct=True, use_color=False,
                                                        surfel_budget=5000, light_samples=1,
                                                        world_samples=8),
                         device=runtime.info.id).rgb
    assert selftest.check_result(rgb) == ""


def test_check_result_rejects_wrong_answers():
    assert "non-finite" in selftest.check_result(np.full((4, 3), np.nan, np.float32))
    assert "red light" in selftest.check_result(np.full((4, 3), 0.9, np.float32))
    assert "implausible" in selftest.check_result(np.full((4, 3), -1.0, np.float32))
    assert "implausible" in selftest.check_result(np.full((4, 3), 5.0, np.float32))


def test_run_self_test_reports_each_device(runtime):
    results = selftest.run_self_test([runtime.info])
    assert len(results) == 1 and results[0].ok, results[0].line()
    assert results[0].seconds > 0 and results[0].first_seconds > 0
    assert "ok" in results[0].line()
