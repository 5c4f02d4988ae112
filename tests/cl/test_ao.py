"""The AO bake (`bake_type` "ao"): the occlusion gather against its numpy twin and closed forms.

Cycles' AO at a point is the cosine-weighted fraction of rays that hit nothing within the
world's AO distance D (docs/design.md section 10). Closed forms used here:

- under the center of a square plate (D infinite): 1 minus four point-to-rectangle form factors;
- on a floor beside an infinite wall at distance x: cosine-weighted directions project to a
  uniform unit disk, those that reach the wall within D are the segment u >= c = x / D, so
  AO = 1 - (acos(c) - c sqrt(1 - c^2)) / pi.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.bake import bake
from addon.core.cluster_tree import build_cluster_tree
from addon.core.gather import Gatherer
from addon.core.gather_reference import gather_reference
from addon.core.scene import Receivers
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels
from geometry import disk, make_scene, quad


def _tree(scene, budget):
    surfels = make_surfels(scene, BakeSettings(surfel_budget=budget))
    return surfels, build_cluster_tree(surfels)


@pytest.mark.parametrize("seed,reach", [(0, np.inf), (1, 0.8), (2, 1.5)])
def test_occlusion_kernel_matches_numpy_twin(runtime, seed, reach):
    """Random triangle soup, a random AO distance: kernel == numpy reference."""
    rng = np.random.default_rng(seed)
    tris = rng.uniform(-1, 1, (40, 3, 3))
    scene = make_scene([(tris, (0.5, 0.5, 0.5), (0, 0, 0))])
    surfels, tree = _tree(scene, 300)
    pos = rng.uniform(-1.2, 1.2, (6, 3))
    nrm = rng.normal(size=(6, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    zero = np.zeros((surfels.count, 3), np.float32)
    got = Gatherer(runtime, tree, occlusion=True).gather(
        pos, nrm, zero, max_distance=None if np.isinf(reach) else reach)
    want = gather_reference(tree, pos, nrm, zero, max_distance=reach, occlusion=True)
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=2e-4)
    assert np.all(got >= 0) and np.all(got <= 1 + 1e-4)
    assert np.all(got[:, 0] == got[:, 1]) and np.all(got[:, 0] == got[:, 2])


def test_distance_only_removes_occluders(runtime):
    """A shorter AO distance never darkens: AO(D) decreases with D, and far beyond all the
    geometry it equals D = infinity."""
    rng = np.random.default_rng(4)
    scene = make_scene([(rng.uniform(-1, 1, (200, 3, 3)), (0.5,) * 3, (0, 0, 0))])
    surfels, tree = _tree(scene, 4000)
    pos = rng.uniform(-1, 1, (64, 3))
    nrm = rng.normal(size=(64, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    zero = np.zeros((surfels.count, 3), np.float32)
    g = Gatherer(runtime, tree, occlusion=True)
    ao = [np.clip(g.gather(pos, nrm, zero, max_distance=d)[:, 0], 0, 1)
          for d in (0.1, 0.5, 1.0, 100.0)]
    for near, far in zip(ao, ao[1:]):  # opened (not splatted) clusters differ a little
        assert np.all(near >= far - 0.02), np.max(far - near)
    np.testing.assert_allclose(ao[-1], np.clip(g.gather(pos, nrm, zero)[:, 0], 0, 1), atol=1e-6)


def _receivers(points, normal=(0.0, 0.0, 1.0)):
    pos = np.asarray(points, np.float64)
    return Receivers(pos, np.tile(normal, (len(pos), 1)), np.full((len(pos), 3), 0.5))


def test_ao_under_a_square_plate(runtime):
    """Points on the axis under a square plate of half-width 1 at heights h (D infinite):
    AO = 1 - 4 F_corner, F_corner the point-to-rectangle form factor with X = Y = 1 / h:
    F = (X / sqrt(1 + X^2) atan(Y / sqrt(1 + X^2)) + (X <-> Y)) / (2 pi).
    Coverage is capped per raster pixel (raster.h) but for the front plane's excess, so the
    gaps between the plate's splats are made up for by its overlaps: measured 0.015 too open
    at h = 0.1, 0.005 at 0.5, exact above (0.03-0.04 below h = 1 with every pixel capped)."""
    h = np.array([0.1, 0.5, 1.0, 2.0])
    plate = quad((0, 0, 0), (0, 1, 0), (1, 0, 0), 16)  # faces -z
    scene = make_scene([(plate, (0.5,) * 3, (0, 0, 0))])
    rec = _receivers(np.column_stack([np.full(4, 0.01), np.full(4, 0.02), -h]))
    got = bake(scene, rec, BakeSettings(bake_type="ao", ao_distance=1e6, surfel_budget=20000),
               runtime=runtime).rgb[:, 0]
    x = 1 / h
    corner = 2 * x / np.sqrt(1 + x * x) * np.arctan(x / np.sqrt(1 + x * x)) / (2 * np.pi)
    np.testing.assert_allclose(got, 1 - 4 * corner, atol=0.02)
    assert np.all(got >= 1 - 4 * corner - 0.01)  # overlaps make up for gaps, not more


def test_ao_in_a_room_corner(runtime):
    """Points on a wall near the edges it shares with a perpendicular wall and the floor, AO
    distance D = 1, against Monte Carlo ray casting of the three planes (cosine-weighted,
    400k rays: standard error 0.0008). Corners are where the gaps between splats of the
    near walls read open when every pixel's coverage is capped at 1: 0.02-0.045 too open,
    now at most 0.0225 (measured)."""
    size = 3.0
    back = quad((size / 2, 0, size / 2), (0, 0, size / 2), (size / 2, 0, 0), 24)  # y = 0, +y
    side = quad((0, size / 2, size / 2), (0, size / 2, 0), (0, 0, size / 2), 24)  # x = 0, +x
    floor = quad((size / 2, size / 2, 0), (size / 2, 0, 0), (0, size / 2, 0), 24)  # z = 0, +z
    scene = make_scene([(t, (0.5,) * 3, (0, 0, 0)) for t in (back, side, floor)])
    s = np.array([0.02, 0.05, 0.1, 0.2, 0.4])
    pos = np.concatenate([np.column_stack([s, 0 * s, s]), np.column_stack([s, 0 * s, 1 + 0 * s])])
    rec = _receivers(pos, normal=(0.0, 1.0, 0.0))
    got = bake(scene, rec, BakeSettings(bake_type="ao", ao_distance=1.0, surfel_budget=20000),
               runtime=runtime).rgb[:, 0]
    rng = np.random.default_rng(0)
    u1, u2 = rng.random(400_000), rng.random(400_000)
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    d = np.column_stack([r * np.cos(phi), np.sqrt(1 - u1), r * np.sin(phi)])  # about +y
    exact = []
    for p in pos:
        with np.errstate(divide="ignore"):
            tx = np.where(d[:, 0] < 0, p[0] / -d[:, 0], np.inf)
            tz = np.where(d[:, 2] < 0, p[2] / -d[:, 2], np.inf)
        exact.append(np.mean(np.minimum(tx, tz) >= 1.0))
    np.testing.assert_allclose(got, exact, atol=0.03)
    assert np.mean(got - np.array(exact)) < 0.012, got - np.array(exact)


def test_ao_beside_a_wall_within_the_distance(runtime):
    """A floor point at distance x from a tall wide wall, AO distance D = 2: the closed form;
    beyond D the wall does not count (AO 1); back faces occlude as front faces do."""
    x = np.array([0.1, 0.5, 1.0, 1.5, 3.0])
    for facing in (-1.0, 1.0):  # the wall's normal toward the points, then away from them
        wall = quad((0, 0, 20), (0, 40 * facing, 0), (0, 0, 20), 24)  # the plane x = 0
        scene = make_scene([(wall, (0.5,) * 3, (0, 0, 0))])
        rec = _receivers(np.column_stack([-x, np.zeros(5), np.full(5, 1e-3)]))
        got = bake(scene, rec, BakeSettings(bake_type="ao", ao_distance=2.0,
                                            surfel_budget=40000), runtime=runtime).rgb[:, 0]
        c = np.minimum(x / 2.0, 1.0)
        exact = 1 - (np.arccos(c) - c * np.sqrt(1 - c * c)) / np.pi
        np.testing.assert_allclose(got, exact, atol=0.03, err_msg=f"wall facing {facing}")


def test_ao_ignores_light_and_color(runtime):
    """Lamps, emission and albedo play no part: the same geometry with an emitter bakes the
    same AO, and AO is grey."""
    plain = make_scene([(disk(0.0, 1.0, facing_up=False), (0.5,) * 3, (0, 0, 0))])
    lit = make_scene([(disk(0.0, 1.0, facing_up=False), (0.9, 0.1, 0.1), (5, 5, 5))])
    rec = _receivers([[0.0, 0.0, -1.0], [0.5, 0.2, -0.5]])
    settings = BakeSettings(bake_type="ao", surfel_budget=5000)
    a = bake(plain, rec, settings, runtime=runtime).rgb
    b = bake(lit, rec, settings, runtime=runtime).rgb
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert np.all(a[:, 0] == a[:, 1]) and np.all(a[:, 1] == a[:, 2])


def test_contact_hides_everything(runtime):
    """A face lying on the floor, facing it (a box's bottom): AO 0, as Cycles' rays starting
    there hit the floor at once; the same face beyond the floor's edge sees nothing (AO 1).
    Kernel and numpy twin agree on both."""
    floor = quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 8)  # faces +z, 2 x 2 m
    scene = make_scene([(floor, (0.5,) * 3, (0, 0, 0))])
    pos = np.array([[0.1, 0.2, 0.0], [-0.6, 0.5, 0.0], [3.0, 0.0, 0.0]])
    rec = _receivers(pos, normal=(0.0, 0.0, -1.0))
    got = bake(scene, rec, BakeSettings(bake_type="ao", surfel_budget=4000),
               runtime=runtime).rgb[:, 0]
    np.testing.assert_allclose(got, [0.0, 0.0, 1.0], atol=1e-4)
    surfels, tree = _tree(scene, 4000)
    nrm = np.tile([0.0, 0.0, -1.0], (3, 1))
    zero = np.zeros((surfels.count, 3), np.float32)
    offset = 1e-3
    kernel = Gatherer(runtime, tree, occlusion=True, offset=offset).gather(pos, nrm, zero)
    twin = gather_reference(tree, pos, nrm, zero, offset=offset, occlusion=True)
    np.testing.assert_allclose(kernel, twin, atol=1e-4)
    np.testing.assert_allclose(kernel[:, 0], [0.0, 0.0, 1.0], atol=1e-4)
