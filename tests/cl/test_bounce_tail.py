"""The bake's later bounces (bake.py with bounces.py): an open scene whose bounces fall off fast
extrapolates its last ones, a closed box of high albedo gathers every one, and the open scene's
extrapolated result matches its fully gathered one."""

from __future__ import annotations

import numpy as np
import pytest

import addon.core.bounces as bounces
from addon.core.bake import bake
from addon.core.scene import LIGHT_SUN, make_light
from addon.core.settings import BakeSettings
from geometry import centroid_receivers, inward_box, make_scene, outward_box, quad


def open_scene():
    """A floor of albedo 0.3 with two boxes on it under a sun, no walls: light escapes."""
    sun = make_light(LIGHT_SUN, direction=(0.3, 0.2, -1.0), power=3.0)
    return make_scene([(quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 8), (0.3,) * 3, (0,) * 3),
                       (outward_box((-0.3, -0.3, 0), (0.0, 0.0, 0.3), 3), (0.3,) * 3, (0,) * 3),
                       (outward_box((0.2, 0.1, 0), (0.5, 0.3, 0.5), 3), (0.3,) * 3, (0,) * 3)],
                      lights=sun)


SETTINGS = BakeSettings(use_direct=False, use_indirect=True, use_color=False, bounces=8,
                        surfel_budget=4000)


def test_an_open_scene_extrapolates_its_last_bounces(runtime, monkeypatch):
    scene = open_scene()
    rec = centroid_receivers(scene)
    tail = bake(scene, rec, SETTINGS, runtime=runtime)
    assert tail.stats["bounce_gathers"] < SETTINGS.bounces - 1
    tolerance = bounces.TAIL_TOLERANCE
    monkeypatch.setattr(bounces, "TAIL_TOLERANCE", 0.0)  # every bounce gathered
    full = bake(scene, rec, SETTINGS, runtime=runtime)
    assert full.stats["bounce_gathers"] == SETTINGS.bounces - 1
    # The tail misses a share of the tolerance of the light overall, and no receiver by more
    # than the tolerance of the brightest one's value.
    assert abs(tail.rgb.sum() / full.rgb.sum() - 1.0) <= 0.5 * tolerance
    np.testing.assert_allclose(tail.rgb, full.rgb, rtol=0,
                               atol=tolerance * float(full.rgb.max()))


@pytest.mark.parametrize("albedo", [0.5, 0.8])
def test_a_closed_box_gathers_every_bounce(runtime, albedo):
    """The furnace: a closed box of uniform emission and albedo; its bounces fall off by the
    albedo, far slower than the tolerance allows to stop."""
    scene = make_scene([(inward_box(1.0, 4), (albedo,) * 3, (1.0, 1.0, 1.0))])
    rec = centroid_receivers(scene, albedo)
    result = bake(scene, rec, SETTINGS, runtime=runtime)
    assert result.stats["bounce_gathers"] == SETTINGS.bounces - 1
