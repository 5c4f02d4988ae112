"""Emissive triangles as lamps for the surfels (addon/core/emitters.py): the records, the
fallback to the gather, and the bake's indirect light the same either way."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core import emitters
from addon.core.bake import bake
from addon.core.direct import light_records
from addon.core.records import LIGHT_FLAG_TWO_SIDED
from addon.core.scene import LIGHT_TRIANGLE, Receivers
from addon.core.settings import BakeSettings
from geometry import centroid_receivers, inward_box, make_scene, quad


def _room_with_panel():
    """A 2 m room (albedo 0.6) with a 0.6 m square light panel (2 x 2 triangles, radiance 5)
    just below its ceiling, facing down."""
    room = inward_box(1.0, 8)
    panel = quad((0.2, -0.1, 0.9), (0.3, 0, 0), (0, -0.3, 0), 2)  # normal -z
    return make_scene([(room, (0.6,) * 3, (0, 0, 0)), (panel, (0.6,) * 3, (5, 5, 5))])


def test_emitter_records():
    scene = _room_with_panel()
    lights = emitters.emitter_lights(scene)
    assert lights.count == 8 and np.all(lights.kind == LIGHT_TRIANGLE)
    np.testing.assert_allclose(lights.power[:, 0].sum(), 5 * np.pi * 0.36, rtol=1e-5)
    np.testing.assert_allclose(lights.direction, np.tile([0, 0, -1.0], (8, 1)), atol=1e-6)
    assert np.all(light_records(lights)["flags"] & LIGHT_FLAG_TWO_SIDED)
    plain = make_scene([(inward_box(1.0, 2), (0.5,) * 3, (0, 0, 0))])
    assert emitters.emitter_lights(plain) is None
    busy = make_scene([(inward_box(1.0, 8), (0.5,) * 3, (1, 1, 1))])  # 768 emissive triangles
    assert emitters.emitter_lights(busy) is None  # gathered instead (MAX_EMITTER_LIGHTS)
    some = emitters.emitter_lights(make_scene([(inward_box(1.0, 4), (0.5,) * 3, (1, 1, 1))]))
    assert some.count == 192 and emitters.emitter_samples(some) == 1
    assert emitters.emitter_samples(lights) == 4


def _form_factor(half: float, h: float) -> float:
    """Point-to-square form factor on the axis, the square's half-width `half` at height h."""
    x = half / h
    return 4 * x / np.sqrt(1 + x * x) * np.arctan(x / np.sqrt(1 + x * x)) / (2 * np.pi) * 2


def test_direct_pass_sees_both_sides_of_a_panel(runtime, monkeypatch):
    """Receivers on the axis of the room's panel, on the ceiling 0.1 m above its back and on
    the floor 1.9 m below its front: the direct pass is L F, the square's form factor, on
    both sides (Cycles' emission is two-sided), within 1%. The gathered emission read the
    back side at half (2.24 where L F = 4.58, the gap between the panel's squares showing
    the black room behind) and stays the fallback for big bakes (RECEIVER_EMITTER_PAIRS)."""
    scene = _room_with_panel()
    rec = Receivers(np.array([[0.2, -0.1, 1.0], [0.2, -0.1, -1.0]]),
                    np.array([[0, 0, -1.0], [0, 0, 1.0]]), np.full((2, 3), 0.6))
    settings = BakeSettings(use_direct=True, use_indirect=False, use_color=False,
                            surfel_budget=20000)
    got = bake(scene, rec, settings, runtime=runtime).rgb[:, 0]
    want = 5 * np.array([_form_factor(0.3, 0.1), _form_factor(0.3, 1.9)])
    np.testing.assert_allclose(got, want, rtol=0.01)
    monkeypatch.setattr(emitters, "RECEIVER_EMITTER_PAIRS", 0)
    gathered = bake(scene, rec, settings, runtime=runtime).rgb[:, 0]
    assert gathered[0] < 0.7 * want[0]  # the gather's known weakness, traced around


@pytest.mark.parametrize("bounces", [1, 2])
def test_bake_with_emitter_lamps_against_the_gathered_emission(runtime, monkeypatch, bounces):
    """Indirect light in a room lit by a panel: emitters traced as lamps (`emitter_samples`)
    or gathered from the cluster tree (MAX_EMITTER_LIGHTS = 0) light the room alike, the
    traced a little more where the gather misses the panel's back side (the ceiling above
    it: see above): on average within 8%, every receiver within 15%."""
    scene = _room_with_panel()
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.9, 0.9, (40, 3))
    pts[:20, 2] = -1.0  # floor, facing up
    pts[20:, 0] = -1.0  # a wall, facing +x
    nrm = np.zeros((40, 3))
    nrm[:20, 2] = 1.0
    nrm[20:, 0] = 1.0
    rec = Receivers(pts, nrm, np.full((40, 3), 0.6))
    settings = BakeSettings(use_direct=False, use_color=False, bounces=bounces,
                            surfel_budget=20000)
    traced = bake(scene, rec, settings, runtime=runtime)
    assert "emission at surfels" not in traced.stats["seconds"]
    monkeypatch.setattr(emitters, "MAX_EMITTER_LIGHTS", 0)
    gathered = bake(scene, rec, settings, runtime=runtime)
    assert "emission at surfels" in gathered.stats["seconds"]
    a, b = traced.rgb[:, 0], gathered.rgb[:, 0]
    assert b.min() > 0
    assert abs(a.mean() / b.mean() - 1) < 0.08, (a.mean(), b.mean())
    np.testing.assert_allclose(a, b, rtol=0.15)


def test_furnace_lit_by_traced_emitters(runtime):
    """A closed box of albedo 0.5 and emission 1 (192 triangles: traced as lamps, one ray each):
    direct light L, indirect after n bounces L (rho + ... + rho^n), within 2%."""
    scene = make_scene([(inward_box(1.0, 4), (0.5,) * 3, (1, 1, 1))])
    assert emitters.emitter_lights(scene) is not None
    rec = centroid_receivers(scene)
    direct = bake(scene, rec, BakeSettings(use_direct=True, use_indirect=False, use_color=False,
                                           surfel_budget=20000), runtime=runtime).rgb
    assert abs(direct.mean() - 1.0) < 0.02
    for bounces in (1, 3):
        settings = BakeSettings(use_direct=False, use_color=False, bounces=bounces,
                                surfel_budget=20000)
        got = bake(scene, rec, settings, runtime=runtime).rgb
        expected = sum(0.5**k for k in range(1, bounces + 1))
        assert abs(got.mean() - expected) < 0.02 * expected, (bounces, got.mean(), expected)
