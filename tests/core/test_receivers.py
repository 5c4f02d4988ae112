"""Vertex receivers and the corner map (`addon.core.receivers`, docs/design.md section 8), and
how the bake insets them (`addon.core.receivers.inset_receivers`).

One receiver per distinct (vertex, corner normal, albedo): a flat-shaded cube has 3 per vertex,
a smooth one 1; every corner maps to a receiver at its vertex with its normal; the inset points
toward the faces' centers; the POINT domain is the mean of the corners.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.receivers import (
    INSET_FRACTION,
    direct_light_points,
    inset_receivers,
    mean_direct_light,
    point_domain_mean,
    vertex_receivers,
)
from addon.core.scene import Receivers

CUBE_VERTICES = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)],
                         np.float64)


def cube_corners(triangulated: bool = False):
    """Corners of the cube [-1, 1]^3: (corner_vertex, face_axis_sign (C, 3), face_index (C,)).

    Quads give 24 corners (3 per vertex); triangles (2 per face) give 36."""
    cv, fn, fi = [], [], []
    face = 0
    for axis in range(3):
        for sign in (-1, 1):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            ring = []
            for a, b in [(-1, -1), (1, -1), (1, 1), (-1, 1)]:
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign, a, b
                ring.append(int(np.flatnonzero(np.all(p == CUBE_VERTICES, axis=1))[0]))
            loops = [ring[:3], [ring[0], ring[2], ring[3]]] if triangulated else [ring]
            n = np.zeros(3)
            n[axis] = sign
            for loop in loops:
                cv += loop
                fn += [n] * len(loop)
                fi += [face] * len(loop)
            face += 1
    return np.array(cv), np.array(fn), np.array(fi)


def smooth_normals(cv: np.ndarray) -> np.ndarray:
    v = CUBE_VERTICES[cv]
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def check_corner_map(vr, cv, cn) -> None:
    """Every corner maps to a receiver at its own vertex, with (about) its own normal."""
    rec = vr.receivers
    assert vr.corner_receiver.shape == (len(cv),)
    assert vr.corner_receiver.min() >= 0 and vr.corner_receiver.max() < rec.count
    np.testing.assert_array_equal(rec.position[vr.corner_receiver], CUBE_VERTICES[cv])
    np.testing.assert_allclose(rec.normal[vr.corner_receiver], cn, atol=1e-6)
    # Every receiver is used by some corner.
    assert np.array_equal(np.unique(vr.corner_receiver), np.arange(rec.count))


@pytest.mark.parametrize("triangulated", [False, True])
def test_flat_cube_has_three_receivers_per_vertex(triangulated):
    """Flat shading: each vertex has corners with 3 distinct face normals -> 24 receivers."""
    cv, fn, _ = cube_corners(triangulated)
    vr = vertex_receivers(CUBE_VERTICES, cv, fn, np.full((len(cv), 3), 0.5))
    assert vr.receivers.count == 24
    check_corner_map(vr, cv, fn)
    per_vertex = np.bincount(cv[np.unique(vr.corner_receiver, return_index=True)[1]],
                             minlength=8)
    assert np.all(per_vertex == 3)


@pytest.mark.parametrize("triangulated", [False, True])
def test_smooth_cube_has_one_receiver_per_vertex(triangulated):
    """Smooth shading: all corners of a vertex share its normal -> 8 receivers."""
    cv, _, _ = cube_corners(triangulated)
    cn = smooth_normals(cv)
    vr = vertex_receivers(CUBE_VERTICES, cv, cn, np.full((len(cv), 3), 0.5))
    assert vr.receivers.count == 8
    check_corner_map(vr, cv, cn)
    np.testing.assert_allclose(np.linalg.norm(vr.receivers.normal, axis=1), 1, atol=1e-6)


def test_albedo_differences_split_receivers():
    """A smooth cube whose top face has another albedo: its 4 vertices get 2 receivers each
    (12 in all); each corner's receiver has the corner's albedo. Flat shading: still 24."""
    cv, fn, fi = cube_corners()
    albedo = np.where((fi == 5)[:, None], [0.9, 0.1, 0.1], [0.5, 0.5, 0.5])
    vr = vertex_receivers(CUBE_VERTICES, cv, smooth_normals(cv), albedo)
    assert vr.receivers.count == 12
    check_corner_map(vr, cv, smooth_normals(cv))
    np.testing.assert_allclose(vr.receivers.albedo[vr.corner_receiver], albedo, atol=1e-6)
    assert vertex_receivers(CUBE_VERTICES, cv, fn, albedo).receivers.count == 24


def test_nearly_equal_normals_merge_to_their_mean():
    """Corners whose normals differ by far less than normal_tolerance share a receiver, whose
    normal is their (normalized) mean."""
    n0 = np.array([0.6, 0.8, 0.0])
    n1 = n0 + np.array([-1e-6, 1e-6, 2e-6])
    vr = vertex_receivers(np.zeros((1, 3)), [0, 0], [n0, n1], np.full((2, 3), 0.5))
    assert vr.receivers.count == 1
    mean = (n0 + n1) / np.linalg.norm(n0 + n1)
    np.testing.assert_allclose(vr.receivers.normal[0], mean, atol=1e-7)
    far = vertex_receivers(np.zeros((1, 3)), [0, 0], [n0, n0 + [0, 0, 1e-3]],
                           np.full((2, 3), 0.5))
    assert far.receivers.count == 2


def test_normal_tolerance_rule():
    """The documented rule: normals that round to the same multiples of normal_tolerance share a
    receiver (Blender gives the corners of a smooth vertex bit-identical normals); normals
    farther apart than the tolerance never do."""
    x0 = 0.6000
    n0 = np.array([x0, np.sqrt(1 - x0 * x0), 0.0])
    n_same = n0 + np.array([2e-6, -1e-6, 0.0])  # rounds to the same grid point
    n_far = np.array([x0 + 3e-4, np.sqrt(1 - (x0 + 3e-4) ** 2), 0.0])
    vr = vertex_receivers(np.zeros((1, 3)), [0, 0, 0], [n0, n_same, n_far],
                          np.full((3, 3), 0.5))
    assert vr.receivers.count == 2
    assert vr.corner_receiver[0] == vr.corner_receiver[1] != vr.corner_receiver[2]


def test_result_does_not_depend_on_corner_order():
    """Shuffling the corners gives each corner the same receiver position, normal, albedo."""
    cv, fn, fi = cube_corners(triangulated=True)
    cn = np.where((fi % 2 == 0)[:, None], fn, smooth_normals(cv))  # mixed hard and smooth
    albedo = np.stack([fi / 6, 1 - fi / 6, np.full(len(fi), 0.5)], 1)
    a = vertex_receivers(CUBE_VERTICES, cv, cn, albedo)
    perm = np.random.default_rng(0).permutation(len(cv))
    b = vertex_receivers(CUBE_VERTICES, cv[perm], cn[perm], albedo[perm])
    assert a.receivers.count == b.receivers.count
    for key in ("position", "normal", "albedo"):
        np.testing.assert_allclose(getattr(b.receivers, key)[b.corner_receiver],
                                   getattr(a.receivers, key)[a.corner_receiver][perm], atol=1e-6)


def test_flat_inset_points_to_the_face_center():
    """Flat cube: each receiver's inset is (face center - vertex): in the face's plane
    (perpendicular to the normal), length sqrt 2, toward the face's middle."""
    cv, fn, _ = cube_corners()
    vr = vertex_receivers(CUBE_VERTICES, cv, fn, np.full((24, 3), 0.5), corner_face_center=fn)
    rec = vr.receivers
    inset = rec.inset[vr.corner_receiver]
    np.testing.assert_allclose(inset, fn - CUBE_VERTICES[cv], atol=1e-6)
    np.testing.assert_allclose(np.sum(rec.inset * rec.normal, axis=1), 0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(rec.inset, axis=1), np.sqrt(2), rtol=1e-6)


@pytest.mark.parametrize("triangulated", [False, True])
def test_smooth_inset_is_the_mean_toward_the_face_centers(triangulated):
    """Smooth cube: the inset is the mean over the vertex's corners of (face center - vertex),
    pointing into the cube (quads: exactly -2/3 of the vertex)."""
    cv, fn, _ = cube_corners(triangulated)
    centers = fn if not triangulated else None
    if triangulated:  # each triangle's own center
        centers = np.repeat(CUBE_VERTICES[cv].reshape(-1, 3, 3).mean(axis=1), 3, axis=0)
    vr = vertex_receivers(CUBE_VERTICES, cv, smooth_normals(cv), np.full((len(cv), 3), 0.5),
                          corner_face_center=centers)
    rec = vr.receivers
    want = np.zeros((rec.count, 3))
    np.add.at(want, vr.corner_receiver, centers - CUBE_VERTICES[cv])
    want /= np.bincount(vr.corner_receiver)[:, None]
    np.testing.assert_allclose(rec.inset, want, atol=1e-6)
    assert np.all(np.sum(rec.inset * -rec.position, axis=1) > 0)
    if not triangulated:
        np.testing.assert_allclose(rec.inset, -2 / 3 * rec.position, atol=1e-6)


def test_no_face_centers_no_inset_and_empty_input():
    """Without corner_face_center the inset is zero; no corners give no receivers."""
    cv, fn, _ = cube_corners()
    vr = vertex_receivers(CUBE_VERTICES, cv, fn, np.full((24, 3), 0.5))
    np.testing.assert_array_equal(vr.receivers.inset, 0)
    empty = vertex_receivers(CUBE_VERTICES, np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)))
    assert empty.receivers.count == 0 and empty.corner_receiver.shape == (0,)


def test_rejects_bad_corner_arrays():
    """Out-of-range corner_vertex and mismatched shapes raise ValueError naming the argument."""
    cv, fn, _ = cube_corners()
    albedo = np.full((24, 3), 0.5)
    with pytest.raises(ValueError, match="corner_vertex"):
        vertex_receivers(CUBE_VERTICES, np.where(cv == 7, 8, cv), fn, albedo)
    with pytest.raises(ValueError, match="corner_vertex"):
        vertex_receivers(CUBE_VERTICES, np.where(cv == 7, -1, cv), fn, albedo)
    with pytest.raises(ValueError, match="corner_normal"):
        vertex_receivers(CUBE_VERTICES, cv, fn[:-1], albedo)
    with pytest.raises(ValueError, match="corner_albedo"):
        vertex_receivers(CUBE_VERTICES, cv, fn, albedo[:, :2])
    with pytest.raises(ValueError, match="corner_face_center"):
        vertex_receivers(CUBE_VERTICES, cv, fn, albedo, corner_face_center=fn[:3])
    with pytest.raises(ValueError, match="vertex_position"):
        vertex_receivers(CUBE_VERTICES[:, :2], cv, fn, albedo)


def test_point_domain_mean_is_the_corner_mean():
    """POINT domain: each vertex gets the mean of its corners' values; a vertex without
    corners gets 0; works for (C,) and (C, K) values."""
    cv, _, _ = cube_corners(triangulated=True)
    cv = np.concatenate([cv, [9, 9]])  # vertex 8 has no corners, vertex 9 two
    rng = np.random.default_rng(0)
    values = rng.uniform(0, 5, (len(cv), 3))
    got = point_domain_mean(values, cv, 10)
    assert got.shape == (10, 3) and got.dtype == np.float32
    for v in range(10):
        want = values[cv == v].mean(axis=0) if np.any(cv == v) else np.zeros(3)
        np.testing.assert_allclose(got[v], want, rtol=1e-6)
    one = point_domain_mean(values[:, 0], cv, 10)
    np.testing.assert_allclose(one, got[:, 0], rtol=1e-6)


def test_inset_moves_at_most_a_tenth_and_max_distance():
    """inset_receivers moves each receiver along its inset by min(0.1 |inset|, max_distance);
    receivers with zero inset do not move at all."""
    rng = np.random.default_rng(1)
    n = 400
    pos = rng.uniform(-5, 5, (n, 3))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    length = np.concatenate([np.zeros(50), 10 ** rng.uniform(-4, 1, n - 50)])
    inset = direction * length[:, None]
    rec = Receivers(pos, direction, np.full((n, 3), 0.5), inset=inset)
    max_distance = 0.03
    moved = inset_receivers(rec, max_distance)
    assert moved.dtype == np.float32 and moved.shape == (n, 3)
    step = moved.astype(np.float64) - rec.position.astype(np.float64)
    dist = np.linalg.norm(step, axis=1)
    want = np.minimum(INSET_FRACTION * length, max_distance)
    assert INSET_FRACTION == 0.1
    np.testing.assert_allclose(dist, want, atol=2e-6)
    assert np.all(dist <= max_distance + 2e-6)
    assert np.all(dist <= 0.1 * length + 2e-6)
    moving = length > 1e-3
    cosang = np.sum(step[moving] * direction[moving], axis=1) / dist[moving]
    assert np.all(cosang > 0.999)
    np.testing.assert_array_equal(inset_receivers(rec, max_distance)[:50], rec.position[:50])
    default = Receivers(pos, direction, np.full((n, 3), 0.5))
    np.testing.assert_array_equal(inset_receivers(default, max_distance), default.position)


def test_smooth_cube_corners_split_by_face_normal_and_stay_outside():
    """Smooth cube with face normals: each corner's face normal is 55 degrees from the
    vertex normal, so the three faces at a vertex get three receivers (Cycles' values differ
    per face there), all with the smooth normal, each with its face as geometric normal; every
    inset, at any fraction, stays on or above every one of its faces' planes (outside the
    cube) instead of sinking toward the cube's center."""
    cv, fn, _ = cube_corners()
    vr = vertex_receivers(CUBE_VERTICES, cv, smooth_normals(cv), np.full((len(cv), 3), 0.5),
                          corner_face_center=fn, corner_face_normal=fn)  # quad centers: fn
    rec = vr.receivers
    assert rec.count == 24
    np.testing.assert_allclose(rec.geometric_normal[vr.corner_receiver], fn, atol=1e-6)
    np.testing.assert_allclose(rec.normal[vr.corner_receiver], smooth_normals(cv), atol=1e-6)
    for fraction in (0.1, 0.5, 1.0):
        moved = rec.position[vr.corner_receiver] + fraction * rec.inset[vr.corner_receiver]
        assert np.all(np.sum((moved - CUBE_VERTICES[cv]) * fn, axis=1) >= -1e-9)


def test_lift_above_faces_on_a_convex_vertex():
    """A vertex of a convex fan (four faces tilted 30 degrees down from the normal's plane):
    the plain mean toward the face centers points below every face; lifted, it is above all
    of them, by the least amount along the normal (one face exactly on its plane, plus the
    margin)."""
    from addon.core.receivers import LIFT_MARGIN, lift_above_faces

    t = np.radians(30)
    fn = np.array([[np.sin(t) * c, np.sin(t) * s, np.cos(t)]
                   for c, s in ((1, 0), (0, 1), (-1, 0), (0, -1))])
    centers = np.array([[-c * np.cos(t), -s * np.cos(t), -np.sin(t)] for c, s in
                        ((1, 0), (0, 1), (-1, 0), (0, -1))]) * 0.5 + np.array([0.1, 0, 0])
    inset = centers.mean(axis=0, keepdims=True)
    normal = np.array([[0.0, 0.0, 1.0]])
    assert np.all(fn @ inset[0] < 0)
    lifted = lift_above_faces(inset, normal, fn, np.zeros(4, np.int64))
    above = fn @ lifted[0]
    assert np.all(above >= 0)
    assert above.min() <= LIFT_MARGIN * np.linalg.norm(inset) + 1e-12
    np.testing.assert_allclose(lifted[0, :2], inset[0, :2])


def test_geometric_normals_split_only_far_from_the_shading_normal():
    """Face normals within 20 degrees of the shading normal fold into it (curved smooth
    meshes keep one receiver per vertex); farther ones are kept."""
    from addon.core.receivers import geometric_normals

    cn = np.tile([0.0, 0.0, 1.0], (2, 1))
    fn = np.array([[np.sin(np.radians(15)), 0, np.cos(np.radians(15))],
                   [np.sin(np.radians(30)), 0, np.cos(np.radians(30))]])
    got = geometric_normals(cn, fn)
    np.testing.assert_allclose(got[0], cn[0])
    np.testing.assert_allclose(got[1], fn[1], rtol=1e-6)


def test_direct_light_points_trace_smooth_edges_twice_and_fold_to_their_mean():
    """Receivers 0 and 2 sit at smooth-shaded edges (geometric normal apart from the shading
    normal): traced near the vertex and again at the inset position, unless buried (2);
    receiver 1 (flat) once. The fold averages the two traces of an edge receiver."""
    pos = np.zeros((3, 3), np.float32)
    normal = np.tile([0.0, 0.0, 1.0], (3, 1)).astype(np.float32)
    geo = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], np.float32)
    inset = np.tile([1.0, 0.0, 0.0], (3, 1)).astype(np.float32)
    rec = Receivers(pos, normal, np.full((3, 3), 0.5), inset=inset, geometric_normal=geo)
    far = np.tile([0.05, 0.0, 0.0], (3, 1)).astype(np.float32)
    points, edge = direct_light_points(rec, far, radius=1.0,
                                       buried=np.array([False, False, True]))
    np.testing.assert_array_equal(edge, [0])
    assert points.shape == (4, 3) and points.dtype == np.float32
    np.testing.assert_allclose(points[:3, 0], 0.01 * 1.0, rtol=1e-5)  # DIRECT_INSET_RADII
    np.testing.assert_allclose(points[3], far[0])
    traced = np.array([[1.0], [2.0], [3.0], [0.0]], np.float32)
    np.testing.assert_allclose(mean_direct_light(traced, edge)[:, 0], [0.5, 2.0, 3.0])
    # No inset (texels): nothing traced twice.
    flat = Receivers(pos, normal, np.full((3, 3), 0.5), geometric_normal=geo)
    points, edge = direct_light_points(flat, pos, radius=1.0)
    assert edge.size == 0 and points.shape == (3, 3)
