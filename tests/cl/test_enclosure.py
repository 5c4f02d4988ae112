"""Enclosed receivers: the back-face fraction kernel against its numpy twin and closed forms,
and the bake silencing a point enclosed by a closed object (addon/core/bake.py, step 5)."""

from __future__ import annotations

import numpy as np

from addon.core.bake import bake
from addon.core.direct import back_face_fraction
from addon.core.direct_reference import back_face_fraction_reference
from addon.core.enclosure import (
    BURIED_BELOW,
    ENCLOSED_FROM,
    ENCLOSURE_MAX_OPEN,
    LEAVING_ENCLOSED_AT,
    LEAVING_ENCLOSED_FROM,
    enclosure_scale,
    max_open_rays,
    open_receivers,
)
from addon.core.receivers import inset_receivers
from addon.core.scene import Receivers
from addon.core.settings import BakeSettings
from geometry import inward_box, make_scene, outward_box, quad


def _outward_box(half: float, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    return inward_box(half, 4)[:, ::-1] + np.asarray(center)


def test_kernel_matches_the_twin_on_random_points(runtime):
    scene = make_scene([(_outward_box(0.4), (0.5,) * 3, (0,) * 3),
                        (inward_box(1.0, 4), (0.5,) * 3, (0,) * 3),
                        (quad((0.3, 0.2, -0.5), (0.3, 0, 0), (0, 0.2, 0.1), 3), (0.5,) * 3,
                         (0,) * 3)])
    rng = np.random.default_rng(3)
    p = rng.uniform(-0.95, 0.95, (300, 3)).astype(np.float32)
    n = rng.normal(size=(300, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    got = back_face_fraction(runtime, scene, p, n)
    want = back_face_fraction_reference(scene, p, n)
    np.testing.assert_array_equal(got, want)
    assert 0 < got.mean() < 1
    # Stopping at the 4th open ray: 0 for those points, the same fraction for the others, and
    # the same weight in the bake either way.
    early = back_face_fraction(runtime, scene, p, n, max_open=ENCLOSURE_MAX_OPEN)
    np.testing.assert_array_equal(early, back_face_fraction_reference(
        scene, p, n, max_open=ENCLOSURE_MAX_OPEN))
    stopped = early != got
    assert stopped.any() and np.all(early[stopped] == 0)
    np.testing.assert_array_equal(enclosure_scale(early), enclosure_scale(got))


def test_closed_forms_inside_outside_and_behind_a_plane(runtime):
    box = make_scene([(_outward_box(0.5), (0.5,) * 3, (0,) * 3)])
    up = np.tile(np.float32([0, 0, 1]), (3, 1))
    points = np.float32([[0, 0, -0.4], [0.2, -0.1, 0.0], [0, 0, 0.6]])  # in, in, above
    np.testing.assert_array_equal(back_face_fraction(runtime, box, points, up), [1, 1, 0])
    # A big square seen from behind covers the cone of half-angle atan(1) above the point:
    # cosine-weighted, sin^2(45 deg) = 1/2 of the rays (32 stratified rays: within 1/8).
    plane = make_scene([(quad((0, 0, 1), (1, 0, 0), (0, 1, 0), 4), (0.5,) * 3, (0,) * 3)])
    frac = back_face_fraction(runtime, plane, np.float32([[0, 0, 0]]), up[:1])
    assert abs(float(frac[0]) - 0.5) <= 0.125  # the plane faces +z: its back is below


def test_a_point_in_a_box_standing_on_the_floor_meets_its_bottom_not_the_floor(runtime):
    """A box's bottom lies on the floor: seen from inside the box the two faces coincide and
    tie, and the back (the box's bottom, the object the ray is inside) wins; the kernel and
    its twin agree. Before the tie rule about half of such rays met the floor's front and a
    point inside the lower of two stacked boxes counted as open (bvh.h BVH_HIT_TIE)."""
    floor = quad((0, 0, 0), (2, 0, 0), (0, 2, 0), 5)  # faces +z
    box = _outward_box(0.25, center=(0.13, -0.07, 0.25))  # bottom at z = 0, on the floor
    scene = make_scene([(floor, (0.5,) * 3, (0,) * 3), (box, (0.5,) * 3, (0,) * 3)])
    rng = np.random.default_rng(5)
    p = np.column_stack([rng.uniform(-0.1, 0.35, 40), rng.uniform(-0.3, 0.15, 40),
                         rng.uniform(0.05, 0.45, 40)]).astype(np.float32)
    down = np.tile(np.float32([0, 0, -1]), (40, 1))
    got = back_face_fraction(runtime, scene, p, down)
    np.testing.assert_array_equal(got, 1.0)
    np.testing.assert_array_equal(back_face_fraction_reference(scene, p, down), 1.0)


def test_a_receiver_whose_inset_lies_inside_another_box_gathers_at_its_open_vertex(runtime):
    """Box A's corner at x = 0.2009 lies 0.9 mm beside box B (x <= 0.2), which overlaps A: the
    corner's inset, a tenth of the way toward its face's center (-x), lies inside B, its
    vertex does not; Cycles evaluates the corner at the vertex, so it gathers there, open. A
    floor receiver under B is buried at both points and stays where it was, closed."""
    floor = quad((0.1, 0.2, 0), (1, 0, 0), (0, 1, 0), 6)
    box_b = outward_box((0, 0, 0), (0.2, 0.2, 0.1), 2)
    box_a = outward_box((-0.1, 0.1, 0), (0.2009, 0.3, 0.1), 2)
    scene = make_scene([(mesh, (0.5,) * 3, (0,) * 3) for mesh in (floor, box_b, box_a)])
    rec = Receivers(position=np.float32([[0.2009, 0.1, 0.05], [0.1, 0.1, 0.0]]),
                    normal=np.float32([[0, -1, 0], [0, 0, 1]]), albedo=np.full((2, 3), 0.5),
                    inset=np.float32([[0.0504 - 0.2009, 0.0, 0.0], [0.02, 0.0, 0.0]]))
    inset = inset_receivers(rec, 0.05)
    assert inset[0, 0] < 0.19  # inside B
    position, opened = open_receivers(runtime, scene, rec, inset, 1e-4, bvh=None)
    np.testing.assert_allclose(position[0], inset_receivers(rec, 1e-4)[0])
    assert opened[0] == 1.0
    np.testing.assert_array_equal(position[1], inset[1])
    assert opened[1] < BURIED_BELOW


def test_enclosure_scale_shape():
    np.testing.assert_allclose(enclosure_scale([0.0, ENCLOSED_FROM, 0.95, 1.0]),
                               [1.0, 1.0, 0.5, 0.0], atol=1e-6)
    # The light surfels send out: 1 up to 28 back hits in 32, 0 from 31.
    np.testing.assert_allclose(
        enclosure_scale([0.0, 28 / 32, 29 / 32, 30 / 32, 31 / 32, 1.0], LEAVING_ENCLOSED_FROM,
                        LEAVING_ENCLOSED_AT), [1.0, 1.0, 2 / 3, 1 / 3, 0.0, 0.0], atol=1e-6)
    # The early stop keeps every fraction the ramp needs: below 1 - max_open / 32 it is 1.
    for enclosed_from, at in ((ENCLOSED_FROM, 1.0), (LEAVING_ENCLOSED_FROM, LEAVING_ENCLOSED_AT)):
        stop = max_open_rays(enclosed_from)
        assert enclosure_scale(1 - stop / 32, enclosed_from, at) == 1.0
        assert enclosure_scale(1 - (stop - 2) / 32, enclosed_from, at) < 1.0


def test_point_under_a_box_standing_on_a_lit_floor_gets_no_light(runtime):
    """The floor under a closed box (it has no bottom: the floor closes it) is dark in Cycles;
    the gather alone lets a few percent leak through the raster cube's coverage gaps."""
    floor = quad((0, 0, 0), (2, 0, 0), (0, 2, 0), 8)
    lid = _outward_box(0.3, (0.0, 0.0, 0.3))
    lid = lid[lid[:, :, 2].max(axis=1) > 1e-6]  # drop the bottom face
    lamp = quad((0, 0, 2.0), (0, 2, 0), (2, 0, 0), 4)  # emissive ceiling facing down
    scene = make_scene([(floor, (0.8,) * 3, (0,) * 3), (lid, (0.8,) * 3, (0,) * 3),
                        (lamp, (0.0,) * 3, (1.0,) * 3)])
    points = np.float32([[0.05, -0.05, 1e-4], [1.2, 1.2, 1e-4]])
    rec = Receivers(points, np.tile([0, 0, 1], (2, 1)), np.ones((2, 3)))
    value = bake(scene, rec, BakeSettings(use_direct=True, use_color=False, surfel_budget=8000),
                 runtime=runtime).rgb
    assert np.all(value[1] > 0.05)
    assert value[0].max() <= 1e-4 * value[1].min()


def _panel_before_a_wall(gap: float = 0.01):
    """A 4 x 4 m white wall (z = 0, facing +z) with a 1 x 1 m light panel `gap` in front of it,
    facing away from it (its back toward the wall), in a black world."""
    wall = quad((0, 0, 0), (2, 0, 0), (0, 2, 0), 16)
    panel = quad((0, 0, gap), (0.5, 0, 0), (0, 0.5, 0), 4)
    return make_scene([(wall, (0.8,) * 3, (0,) * 3), (panel, (0,) * 3, (1.0,) * 3)])


def test_an_emitters_back_counts_as_a_back_only_for_light_leaving(runtime):
    """A point on the wall behind a light panel is lit by the panel's back (Cycles' emission
    is two-sided): not enclosed for the light arriving there (emitters_two_sided, the
    default). For the light leaving it the panel is a lid: nearly every ray meets its back."""
    scene = _panel_before_a_wall()
    points = np.float32([[0.1, -0.2, 0.0], [1.5, 1.5, 0.0]])  # behind the panel, in the open
    up = np.tile(np.float32([0, 0, 1]), (2, 1))
    arriving = back_face_fraction(runtime, scene, points, up)
    leaving = back_face_fraction(runtime, scene, points, up, emitters_two_sided=False)
    np.testing.assert_array_equal(arriving, [0, 0])
    # Rays from 1 cm under a 1 m panel miss it only within 1.2 degrees of the wall.
    assert leaving[0] >= 31 / 32 and leaving[1] == 0
    for two_sided in (True, False):
        np.testing.assert_array_equal(
            back_face_fraction(runtime, scene, points, up, emitters_two_sided=two_sided),
            back_face_fraction_reference(scene, points, up, emitters_two_sided=two_sided))


def test_the_wall_behind_a_light_panel_does_not_shine_through_it(runtime):
    """Indirect light at a point 2 m in front of the panel. Exact: only the wall beside the
    panel's edges reflects light toward it, lit by the panel's back at grazing angles:
    integrated across an edge, 0.8 * L * gap / 2 per metre of edge, 1.6% of the panel's own
    light (4 m of edge, 1 m^2 panel). The wall behind the panel, lit as brightly as the
    panel itself, lies 1 cm behind it, within the raster's depth tolerance, and showed through
    it: 77% of the direct light before its light leaving was silenced (enclosure.py), 12%
    after. What is left: wall pieces within a few cm of the panel's edges that reach out
    beside it are open, and each radiates the light of its open part over its whole disk."""
    scene = _panel_before_a_wall()
    rec = Receivers(np.float32([[0.0, 0.0, 2.0]]), np.float32([[0, 0, -1]]), np.ones((1, 3)))
    settings = dict(use_color=False, surfel_budget=20000)
    direct = bake(scene, rec, BakeSettings(use_direct=True, use_indirect=False, **settings),
                  runtime=runtime).rgb[0, 0]
    indirect = bake(scene, rec, BakeSettings(use_direct=False, use_indirect=True, bounces=1,
                                             **settings), runtime=runtime).rgb[0, 0]
    print(f"direct {direct:.4f} indirect {indirect:.4f} ratio {indirect / direct:.4f}")
    assert direct > 0.05
    assert indirect <= 0.15 * direct


def test_surfels_buried_in_another_object_are_left_out_of_the_tree(runtime):
    """A wall box sunk 15 cm into a floor slab: the wall's sides below the slab's top and the
    slab's top under the wall are closed at every point (buried) and the light bake's tree
    holds every other surfel; at the junction those dark buried pieces had joined the
    visible faces' front layers (enclosure.py)."""
    from addon.core.bvh import TriangleBVH
    from addon.core.enclosure import StraddlingSurfels
    from addon.core.surfels import make_surfels

    slab_lo, slab_hi = np.array([-1.0, -1.0, -0.3]), np.array([1.0, 1.0, 0.0])
    wall_lo, wall_hi = np.array([-0.1, -0.6, -0.15]), np.array([0.1, 0.6, 0.8])
    slab = (inward_box(1.0, 8)[:, ::-1] + 1.0) * 0.5 * (slab_hi - slab_lo) + slab_lo
    wall = (inward_box(1.0, 6)[:, ::-1] + 1.0) * 0.5 * (wall_hi - wall_lo) + wall_lo
    scene = make_scene([(slab, (0.5,) * 3, (0,) * 3), (wall, (0.5,) * 3, (0,) * 3)])
    settings = BakeSettings(surfel_budget=6000, bounces=1, use_direct=False)
    surfels = make_surfels(scene, settings)
    straddling = StraddlingSurfels.find(runtime, scene, surfels, TriangleBVH.build(scene))

    def inside(p, lo, hi, eps=1e-4):
        return np.all((p >= lo - eps) & (p <= hi + eps), axis=1)

    p = surfels.position.astype(np.float64)
    in_wall, in_slab = inside(p, wall_lo, wall_hi), inside(p, slab_lo, slab_hi)
    # The pieces wholly inside the other box, corners and all, 1 cm off its faces (a piece
    # with a corner above the slab's top straddles it: its open part is seen).
    corners = np.where(surfels.is_piece[:, None, None], surfels.piece, p[:, None, :])

    def deep_in(lo, hi):
        return np.all((corners > lo + 0.01) & (corners < hi - 0.01), axis=(1, 2))

    deep = deep_in(wall_lo, wall_hi) | deep_in(slab_lo, slab_hi)
    assert deep.sum() > 20
    assert straddling.buried[deep].all()
    assert not straddling.buried[~(in_wall & in_slab)].any()  # open faces are never buried
    rec = Receivers(np.float32([[0.5, 0.0, 0.0], [0.1, 0.0, 0.4]]),
                    np.float32([[0, 0, 1], [1, 0, 0]]), np.full((2, 3), 0.5, np.float32))
    result = bake(scene, rec, settings, runtime=runtime)
    assert result.stats["surfels"] == surfels.count - int(straddling.buried.sum())
