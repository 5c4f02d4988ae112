"""A vertex standing on another surface sees that surface's light at its foot
(addon/core/contact_light.py)."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.bake import bake
from addon.core.contact_light import dropped_share, find_feet, foot_light
from addon.core.direct import direct_light, touching_triangle
from addon.core.direct_reference import touching_triangle_reference
from addon.core.receivers import vertex_receivers
from addon.core.scene import LIGHT_SUN, make_light
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels, target_surfel_radius
from geometry import make_scene, outward_box, quad

HALF, HEIGHT = 0.2, 0.1  # the box: [-HALF, HALF]^2 x [0, HEIGHT] on a floor at z = 0
SUN = np.array([np.cos(np.radians(60.0)), 0.0, np.sin(np.radians(60.0))])  # toward the sun
ALBEDO = 0.5


def box_on_floor_scene(sun=None):
    """A 4 x 4 m floor, a closed box standing on it and (by default) a sun 60 degrees up in
    the +x direction, no sky: the box's shadow covers the floor along its -x side for 6 cm."""
    sun = make_light(LIGHT_SUN, direction=-SUN, power=3.0) if sun is None else sun
    return make_scene([(quad((0, 0, 0), (2, 0, 0), (0, 2, 0), 16), (ALBEDO,) * 3, (0,) * 3),
                       (outward_box((-HALF, -HALF, 0), (HALF, HALF, HEIGHT), 4), (ALBEDO,) * 3,
                        (0,) * 3)], lights=sun)


def quad_grid(origin, u, v, normal, n: int = 4):
    """A face origin + [0, 1] u + [0, 1] v as a mesh of n x n quads of one normal: vertex
    positions, each corner's vertex, its face's center and normal."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    vertices = (np.asarray(origin, np.float64) + (i.reshape(-1, 1) / n) * np.asarray(u)
                + (j.reshape(-1, 1) / n) * np.asarray(v))
    corner_vertex, center = [], []
    for a in range(n):
        for b in range(n):
            quad_vertices = [a * (n + 1) + b, (a + 1) * (n + 1) + b, (a + 1) * (n + 1) + b + 1,
                             a * (n + 1) + b + 1]
            corner_vertex += quad_vertices
            center += [vertices[quad_vertices].mean(axis=0)] * 4
    return (vertices, np.array(corner_vertex), np.array(center),
            np.tile(np.asarray(normal, np.float64), (len(corner_vertex), 1)))


def side_grid(x: float, n: int = 4):
    """The box's side face at x = +-HALF (normal sign(x) * X) as quad_grid's mesh."""
    return quad_grid((x, -HALF, 0.0), (0.0, 2 * HALF, 0.0), (0.0, 0.0, HEIGHT),
                     (np.sign(x), 0.0, 0.0), n)


def grid_receivers(grid):
    vertices, corner_vertex, center, normal = grid
    vr = vertex_receivers(vertices.astype(np.float32), corner_vertex, normal,
                          np.full(normal.shape, ALBEDO), corner_face_center=center,
                          corner_face_normal=normal)
    return vertices, vr


def side_receivers(x: float):
    return grid_receivers(side_grid(x))


def test_touching_rays_match_the_twin(runtime):
    """The kernel's nearest front hit within reach is its numpy twin's, on random points
    around the box's foot (some with nothing in reach)."""
    scene = box_on_floor_scene()
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(-0.4, 0.4, 300), rng.uniform(-0.4, 0.4, 300),
                         rng.uniform(0.001, 0.1, 300)]).astype(np.float32)
    n = rng.normal(size=(300, 3))
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    got, got_t = touching_triangle(runtime, scene, p, n, samples=8, reach=0.05)
    want, want_t = touching_triangle_reference(scene, p, n, samples=8, reach=0.05)
    assert 0.1 < np.mean(got >= 0) < 0.9
    same = got == want
    # Rays that graze a triangle's edge may hit either neighbor: the distances agree anyway.
    assert same.mean() > 0.97
    np.testing.assert_allclose(got_t, want_t, rtol=1e-4, atol=1e-6)


def test_dropped_share_of_a_wall_on_a_floor_is_half():
    """A vertical face standing on a floor: the pixels below the floor are half of its
    cosine-weighted hemisphere (give or take the pixels the plane cuts)."""
    n = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.6, 0.8, 0]])
    share = dropped_share(n, n, np.tile([0, 0, 1.0], (3, 1)), 8)
    np.testing.assert_allclose(share, 0.5, atol=0.03)
    # A face tilted toward the floor drops more; one on a floor it faces away from, nothing.
    assert dropped_share([[0.8, 0, -0.6]], [[0.8, 0, -0.6]], [[0, 0, 1.0]], 8)[0] > 0.75
    assert dropped_share([[0, 0, 1.0]], [[0, 0, 1.0]], [[0, 0, 1.0]], 8)[0] == 0


def test_the_box_sides_bottom_vertices_stand_on_the_floor(runtime):
    """Only the bottom row of a side stands on the floor (its ends too: the floor goes on
    around the box's corners), not the vertices up the face."""
    scene = box_on_floor_scene()
    vertices, vr = side_receivers(HALF)
    radius = target_surfel_radius(scene, BakeSettings())
    feet = find_feet(runtime, scene, vr.receivers, vr.corners, step=0.05 * radius,
                     radius=radius, res=8)
    standing = vr.receivers.position[feet.receiver]
    assert np.all(np.abs(standing[:, 2]) < 1e-6)
    assert feet.count == 5  # the bottom row, corners included
    np.testing.assert_allclose(feet.plane_normal, np.tile([0, 0, 1], (5, 1)), atol=1e-6)
    # The feet lie on the floor, just out of the face.
    assert np.all(np.abs(feet.point[..., 2]) < 1e-6)
    assert np.all(feet.point[..., 0] > HALF)


@pytest.mark.parametrize("side", [HALF, -HALF])
def test_a_box_sides_bottom_edge_sees_the_floor_at_its_foot(runtime, side):
    """The sunlit side's bottom edge sees the sunlit floor below the floor's plane (half of
    its cosine-weighted hemisphere) and the black sky above it: the floor's radiance, its
    albedo times the sun's light, over 2. The shadowed side's bottom edge stands in the box's
    shadow and reads 0: the floor beyond the shadow, 6 cm out, is not at its foot."""
    scene = box_on_floor_scene()
    vertices, vr = side_receivers(side)
    result = bake(scene, vr.receivers, ONE_BOUNCE, runtime=runtime, corners=vr.corners)
    value = result.corner_rgb[:, 0]
    middle = bottom_middle(vertices, side)
    floor_light = ALBEDO * 3.0 * SUN[2] / np.pi
    if side > 0:
        np.testing.assert_allclose(value[middle], floor_light / 2, rtol=0.03)
    else:
        assert np.all(value[middle] < 0.01 * floor_light), value[middle]


def test_under_a_sun_overhead_the_foot_sees_half_of_it(runtime):
    """A large sun straight overhead: at the foot of a side the box hides half of its disk,
    a centimetre out none of it. Cycles' value at the bottom edge is the foot's: the floor's
    radiance there (half the sun's light times the albedo) over 2. The receivers up to 2
    surfel radii up the face, without the feet, saw the floor out past the penumbra and read
    too much."""
    sun = make_light(LIGHT_SUN, direction=(0, 0, -1), power=3.0, sun_half_angle=0.17)
    scene = box_on_floor_scene(sun)
    vertices, vr = side_receivers(HALF)
    middle = bottom_middle(vertices, HALF)
    open_floor = direct_light(runtime, scene, np.float32([[1.5, 1.5, 0]]),
                              np.float32([[0, 0, 1]]), ONE_BOUNCE)[0, 0]
    want = ALBEDO * open_floor / 2 / 2
    value = bake(scene, vr.receivers, ONE_BOUNCE, runtime=runtime,
                 corners=vr.corners).corner_rgb[:, 0]
    np.testing.assert_allclose(value[middle], want, rtol=0.03)
    plain = bake(scene, vr.receivers, ONE_BOUNCE, runtime=runtime).rgb[:, 0]
    assert np.all(plain[vr.corner_receiver[middle]] > 1.3 * want)


ONE_BOUNCE = BakeSettings(use_direct=False, use_indirect=True, use_color=False, bounces=1)


def bottom_middle(vertices: np.ndarray, side: float) -> np.ndarray:
    """bool (C,): the corners of side_grid(side) on the bottom edge, but its ends."""
    corner_vertex = side_grid(side)[1]
    z, y = vertices[corner_vertex, 2], vertices[corner_vertex, 1]
    return (z == 0) & (np.abs(y) < HALF - 1e-6)


def test_a_shelf_against_a_wall_borrows_the_light_of_the_wall_above_it(runtime):
    """A 4 cm shelf against a wall: its top's back edge stands on the wall just above the
    shelf, and the wall surfels whose later bounces and albedo stand for the foot's are those
    above the shelf, not the nearer ones under it, in its shade (the suite's closed room read
    0.98 there where Cycles gives 1.39). With later bounces of 1 above the shelf and 0 under
    it, no direct light and nothing emitted, the foot sends exactly the dropped share."""
    top = 1.04
    wall = quad((0, 1, 1), (1, 0, 0), (0, 0, 1), 8)  # the plane y = 1, facing -y
    shelf = outward_box((-0.5, 0.6, 1.0), (0.5, 1.0, top), 4)
    scene = make_scene([(wall, (ALBEDO,) * 3, (0,) * 3), (shelf, (ALBEDO,) * 3, (0,) * 3)])
    n = 4  # the shelf's top as n x n quads, its back row of vertices on the wall
    _, vr = grid_receivers(quad_grid((-0.5, 0.6, top), (1.0, 0.0, 0.0), (0.0, 0.4, 0.0),
                                     (0.0, 0.0, 1.0), n))
    settings = BakeSettings(surfel_budget=20000)
    radius = target_surfel_radius(scene, settings)
    feet = find_feet(runtime, scene, vr.receivers, vr.corners, step=0.05 * radius,
                     radius=radius, res=8)
    on_wall = np.abs(vr.receivers.position[feet.receiver, 1] - 1.0) < 1e-6
    assert on_wall.sum() == n + 1  # the back row stands on the wall
    np.testing.assert_allclose(feet.out[on_wall], np.tile([0, 0, 1], (n + 1, 1)), atol=1e-6)
    surfels = make_surfels(scene, settings)
    later = np.where(surfels.position[:, 2:3] > top, 1.0, 0.0).astype(np.float32)
    got = foot_light(feet, surfels, lambda p, nn: np.zeros((len(p), 3), np.float32),
                     np.repeat(later, 3, axis=1), np.ones(surfels.count, np.float32),
                     np.zeros((surfels.count, 3), np.float32))
    np.testing.assert_allclose(got[on_wall, 0], feet.below[on_wall], rtol=1e-5)


@pytest.mark.parametrize("lift", [0.3, 1.3])
def test_a_box_hovering_just_over_the_floor_has_feet_spread_out_along_its_view(runtime, lift):
    """A box `lift` surfel radii over the floor: within HOVER_RADII its sides' bottom vertices
    hover over the floor and their feet lie on it, out of the face where directions about the
    normal meet the plane (the farthest at most tan(HOVER_MAX) heights out), on the sunlit side
    reading the floor's light as a standing box's do; higher up they have no feet."""
    from addon.core.contact_light import FOOT_STEP, HOVER_MAX, HOVER_RADII

    radius = target_surfel_radius(box_on_floor_scene(), BakeSettings())
    h = lift * radius
    scene = make_scene([(quad((0, 0, 0), (2, 0, 0), (0, 2, 0), 16), (ALBEDO,) * 3, (0,) * 3),
                        (outward_box((-HALF, -HALF, h), (HALF, HALF, h + HEIGHT), 4),
                         (ALBEDO,) * 3, (0,) * 3)],
                       lights=make_light(LIGHT_SUN, direction=-SUN, power=3.0))
    vertices, corner_vertex, center, normal = side_grid(HALF)
    vertices = vertices + (0.0, 0.0, h)
    _, vr = grid_receivers((vertices, corner_vertex, center + (0.0, 0.0, h), normal))
    feet = find_feet(runtime, scene, vr.receivers, vr.corners, step=0.05 * radius,
                     radius=radius, res=8)
    if lift > HOVER_RADII:
        assert feet.count == 0
        return
    assert feet.count >= 3  # the bottom row (its 8 rays a corner may miss the floor at 0.3 r)
    assert np.all(np.abs(vr.receivers.position[feet.receiver, 2] - h) < 1e-6)
    assert np.all(np.abs(feet.point[..., 2]) < 1e-6)  # on the floor
    out = feet.point[..., 0] - HALF
    assert np.all(out > 0) and np.all(np.diff(out, axis=1) >= -1e-7)  # spread out, in order
    assert out.max() <= FOOT_STEP * radius + h * np.tan(HOVER_MAX) + 1e-6
    result = bake(scene, vr.receivers, ONE_BOUNCE, runtime=runtime, corners=vr.corners)
    hovering = np.isin(vr.corner_receiver, feet.receiver)
    middle = bottom_middle(vertices - (0.0, 0.0, h), HALF) & hovering
    assert middle.any()
    floor_light = ALBEDO * 3.0 * SUN[2] / np.pi
    np.testing.assert_allclose(result.corner_rgb[middle, 0], floor_light / 2, rtol=0.05)
