"""The brute-force ray-traced gather (`raytraced_gather.raytraced_gather`, what
`tests/bench/gather_vs_raytrace.py` compares the gather with) against a closed form, and the
kernel's gather against it: in a closed box lit only on its ceiling, and under a lit ceiling
seen past the edge of a thick slab."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.cluster_tree import build_cluster_tree
from addon.core.gather import Gatherer
from addon.core.raytraced_gather import raytraced_gather
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels
from geometry import inward_box, make_scene, outward_box, quad


def ceiling_view_factor() -> float:
    """Point at the center of a cube's floor to its ceiling (any size: side = height):
    four corner rectangles of the differential-area-to-parallel-rectangle form."""
    a = 0.5  # rectangle side / height
    s = a / np.sqrt(1 + a * a)
    return 4 * 2 * s * np.arctan(s) / (2 * np.pi)


@pytest.fixture(scope="module")
def lit_ceiling():
    """A closed cube [-1, 1]^3 seen from inside; surfel radiance 1 on the ceiling, 0 elsewhere."""
    scene = make_scene([(inward_box(1.0, 6), (0.5,) * 3, (0, 0, 0))])
    surfels = make_surfels(scene, BakeSettings(surfel_budget=6000))
    on_ceiling = (surfels.position[:, 2] > 0.999) & (surfels.normal[:, 2] < -0.999)
    radiance = np.where(on_ceiling[:, None], 1.0, 0.0).astype(np.float32) * np.ones(3, np.float32)
    return scene, surfels, radiance


def test_raytraced_gather_matches_the_view_factor(lit_ceiling):
    scene, surfels, radiance = lit_ceiling
    value, rays = raytraced_gather(scene, surfels, radiance, np.array([0.0, 0.0, -1.0 + 1e-3]),
                                   np.array([0.0, 0.0, 1.0]), count=40000, seed=3)
    want = ceiling_view_factor()
    assert rays.shape == (40000, 6)
    np.testing.assert_allclose(value, want, rtol=0.03)


def test_back_faces_give_nothing(lit_ceiling):
    """From above the box, looking down at its outside (the backs of the inward faces)."""
    scene, surfels, radiance = lit_ceiling
    value, _ = raytraced_gather(scene, surfels, np.ones_like(radiance),
                                np.array([0.0, 0.0, 3.0]), np.array([0.0, 0.0, -1.0]),
                                count=2000)
    assert np.all(value == 0.0)


def test_kernel_gather_agrees_with_ray_tracing(runtime, lit_ceiling):
    """Floor center, a wall's center and a point near a floor corner: the gather within 4% of
    the ray-traced value (the raster cube's resolution and the clusters are its error)."""
    scene, surfels, radiance = lit_ceiling
    points = np.array([[0.0, 0.0, -0.999], [0.999, 0.0, 0.0], [-0.8, -0.8, -0.999]])
    normals = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    gatherer = Gatherer(runtime, build_cluster_tree(surfels), offset=1e-4)
    got = gatherer.gather(points.astype(np.float32), normals.astype(np.float32), radiance)
    for k in range(len(points)):
        want, _ = raytraced_gather(scene, surfels, radiance, points[k], normals[k],
                                   count=20000, seed=k)
        np.testing.assert_allclose(got[k], want, rtol=0.04, err_msg=f"point {points[k]}")


def test_lit_ceiling_past_the_edge_of_a_thick_slab(runtime):
    """A lit ceiling (z = 2) seen from the floor past the edge of a closed 10 cm slab (x < 0,
    z in [0.9, 1]): the pixels along the edge show the slab's dark bottom and the ceiling
    beyond. The slab's top faces away from the receivers; were it to add its coverage to the
    bottom's layer, the ceiling's share of those pixels would be lost (measured: 0.958x and
    0.948x of the ray-traced value; 0.991x and 1.017x with raster.h's rule that a surface
    facing the receiver hides the back faces behind it)."""
    ceiling = quad((0.0, 0.0, 2.0), (0.0, 3.0, 0.0), (3.0, 0.0, 0.0), 12)  # normal -z
    slab = outward_box((-2.0, -2.0, 0.9), (0.0, 2.0, 1.0), 8)
    scene = make_scene([(ceiling, (0.5,) * 3, (0, 0, 0)), (slab, (0.5,) * 3, (0, 0, 0))])
    surfels = make_surfels(scene, BakeSettings(surfel_budget=8000))
    on_ceiling = (surfels.position[:, 2] > 1.999) & (surfels.normal[:, 2] < -0.999)
    radiance = np.where(on_ceiling[:, None], 1.0, 0.0).astype(np.float32) * np.ones(3, np.float32)
    points = np.array([[0.3, 0.0, 0.0], [0.6, 0.0, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    gatherer = Gatherer(runtime, build_cluster_tree(surfels), offset=1e-4)
    got = gatherer.gather(points.astype(np.float32), normals.astype(np.float32), radiance)
    for k in range(len(points)):
        want, _ = raytraced_gather(scene, surfels, radiance, points[k], normals[k],
                                   count=20000, seed=10 + k)
        np.testing.assert_allclose(got[k], want, rtol=0.035, err_msg=f"point {points[k]}")


def test_lit_room_past_a_wall_under_one_ceiling(runtime, monkeypatch):
    """A dark room beside a lit one, a 12 cm wall between them up to a ceiling that spans both
    (one surface, as a slab over two rooms is): clusters of the ceiling reach across the wall's
    top, and splatted whole their lit half shone into the dark room. OPEN_BEHIND opens a cluster
    whose box center lies behind the wall's plane where the wall fills the pixel, and
    FRONT_FILLS lets a wall that its splats cover to 0.85 hide: kernel == twin with the rules,
    and they cut the floor points' light by 17-29% (ray traced 0.062 and 0.034; with the rules
    0.145 and 0.102, without 0.205 and 0.123). What is left comes from the corner where
    the wall meets the ceiling: the front layer keeps one plane, the ceiling's, and the lit
    ceiling beyond the wall lies on it (docs/design.md section 4)."""
    import addon.core.gather as gather_module
    from addon.core.gather_reference import gather_reference

    ceiling = quad((0.0, 0.0, 2.5), (0.0, 1.5, 0.0), (3.0, 0.0, 0.0), 16)  # normal -z
    floor = quad((0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (0.0, 1.5, 0.0), 16)
    wall = outward_box((-0.06, -1.5, 0.0), (0.06, 1.5, 2.5), 8)
    scene = make_scene([(p, (0.5,) * 3, (0, 0, 0)) for p in (ceiling, floor, wall)])
    surfels = make_surfels(scene, BakeSettings(surfel_budget=6000))
    lit = (surfels.position[:, 0] > 0.06) & (surfels.position[:, 2] > 2.49)
    radiance = np.where(lit[:, None], 10.0, 0.1).astype(np.float32) * np.ones(3, np.float32)
    tree = build_cluster_tree(surfels)
    points = np.array([[-0.6, 0.3, 0.0], [-2.5, -0.5, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    got = Gatherer(runtime, tree, offset=1e-4).gather(points, normals, radiance)
    want = gather_reference(tree, points, normals, radiance, offset=1e-4)
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=2e-4 * want.max())
    defines = gather_module.kernel_defines
    monkeypatch.setattr(gather_module, "kernel_defines",
                        lambda: {**defines(), "OPEN_BEHIND": "0", "FRONT_FILLS": "1.0f"})
    without = Gatherer(runtime, tree, offset=1e-4).gather(points, normals, radiance)
    assert np.all(got.mean(axis=1) < 0.9 * without.mean(axis=1)), (got, without)


def test_a_lit_floor_seen_past_boxes_standing_on_it(runtime):
    """A lit floor with a grid of dark boxes standing on it, seen at grazing angles from a
    point on a wall beside it: splatted whole, the floor's clusters showed the floor the boxes
    hide, in the boxes' depth range, and the raster cube added both up (the suite's clutter
    room: its walls 1.16-1.24x of Cycles). Clusters with objects standing on them
    (NODE_CLUTTERED, occluded_clusters.py) are splatted only when smaller: kernel == twin with
    the flags, and the gather is nearer the ray-traced value than without them at each point
    (measured: 1.13x / 1.13x / 1.08x of it, without 1.17x / 1.15x / 1.18x: the floor's pieces
    beside a box still share its depth range in part)."""
    from addon.core.gather_reference import gather_reference
    from addon.core.occluded_clusters import occluder_flags
    from addon.core.records import NODE_CLUTTERED

    floor = quad((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), (0.0, 1.5, 0.0), 16)
    boxes = [outward_box((x - 0.07, y - 0.07, 0.0), (x + 0.07, y + 0.07, 0.14), 2)
             for x in np.linspace(-1.1, 1.1, 6) for y in np.linspace(-1.1, 1.1, 6)]
    scene = make_scene([(floor, (0.5,) * 3, (0, 0, 0)),
                        (np.concatenate(boxes), (0.5,) * 3, (0, 0, 0))])
    settings = BakeSettings(surfel_budget=8000)
    surfels = make_surfels(scene, settings)
    on_floor = (surfels.position[:, 2] < 1e-3) & (surfels.normal[:, 2] > 0.999)
    radiance = np.where(on_floor[:, None], 1.0, 0.05).astype(np.float32) * np.ones(3, np.float32)
    tree = build_cluster_tree(surfels)
    radius = float(np.median(surfels.radius))
    flags = occluder_flags(runtime, scene, tree, radius, None)
    assert 0.1 < np.mean(flags & NODE_CLUTTERED > 0) < 0.9
    points = np.array([[-1.55, 0.0, 0.5], [-1.55, 0.6, 0.3], [0.3, 1.55, 0.4]])
    normals = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    plain = Gatherer(runtime, tree, offset=1e-4).gather(points, normals, radiance)
    tree.nodes["flags"] |= flags
    got = Gatherer(runtime, tree, offset=1e-4).gather(points, normals, radiance)
    twin = gather_reference(tree, points[:1], normals[:1], radiance, offset=1e-4)
    np.testing.assert_allclose(got[:1], twin, rtol=2e-3, atol=2e-4 * twin.max())
    excess, excess_without = [], []
    for k in range(len(points)):
        want, _ = raytraced_gather(scene, surfels, radiance, points[k], normals[k],
                                   count=20000, seed=20 + k)
        print(f"point {points[k]}: traced {want[0]:.4f}, flagged {got[k, 0]:.4f}, "
              f"without {plain[k, 0]:.4f}")
        assert abs(got[k, 0] - want[0]) < abs(plain[k, 0] - want[0]), k
        np.testing.assert_allclose(got[k], want, rtol=0.15, err_msg=f"point {points[k]}")
        excess.append(got[k, 0] / want[0] - 1.0)
        excess_without.append(plain[k, 0] / want[0] - 1.0)
    assert np.mean(excess) < 0.8 * np.mean(excess_without), (excess, excess_without)
