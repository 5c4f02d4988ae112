"""Texel receivers and margin (addon/core/texels.py) against brute force and closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.texels import extend_margin, rasterize_uv, texel_receivers

SQUARE = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)


def _inside(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Brute-force point-in-triangle (either winding), points p (N, 2)."""
    a, b, c = tri
    def cross(o, e, q):
        return (e[0] - o[0]) * (q[:, 1] - o[1]) - (e[1] - o[1]) * (q[:, 0] - o[0])
    d = np.stack([cross(a, b, p), cross(b, c, p), cross(c, a, p)])
    return np.all(d >= 0, axis=0) | np.all(d <= 0, axis=0)


def test_unit_square_covers_every_texel_once_at_its_center():
    cov = rasterize_uv(SQUARE, 16)
    assert cov.count == 256 and np.array_equal(cov.texel, np.arange(256))
    assert cov.center_covered.all() and cov.overlap_texels == 0
    # World = an affine map of UV: each receiver sits at its texel center's image.
    world = np.concatenate([SQUARE * [2.0, 3.0], np.zeros((2, 3, 1))], axis=2)
    normals = np.tile([0.0, 0.0, 1.0], (2, 3, 1))
    rec = texel_receivers(cov, world, normals)
    y, x = np.divmod(cov.texel, 16)
    np.testing.assert_allclose(rec.position[:, 0], (x + 0.5) / 16 * 2.0, atol=1e-6)
    np.testing.assert_allclose(rec.position[:, 1], (y + 0.5) / 16 * 3.0, atol=1e-6)
    np.testing.assert_allclose(rec.normal, np.tile([0, 0, 1], (256, 1)), atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_centers_match_brute_force_and_touched_texels_are_a_superset(seed):
    rng = np.random.default_rng(seed)
    size = 48
    tri = rng.uniform(0.05, 0.95, (1, 3, 2))
    cov = rasterize_uv(tri, size)
    y, x = np.divmod(np.arange(size * size), size)
    centers = np.column_stack([(x + 0.5) / size, (y + 0.5) / size])
    want = np.flatnonzero(_inside(tri[0], centers))
    np.testing.assert_array_equal(np.sort(cov.texel[cov.center_covered]), want)
    # Any texel the triangle overlaps (dense subsamples) gets a value.
    sub = (np.arange(8) + 0.5) / 8
    sx, sy = np.meshgrid(sub, sub)
    touched = set()
    for t in range(size * size):
        ty, tx = divmod(t, size)
        pts = np.column_stack([(tx + sx.ravel()) / size, (ty + sy.ravel()) / size])
        if _inside(tri[0], pts).any():
            touched.add(t)
    assert touched <= set(cov.texel.tolist())
    # Barycentrics reproduce each point inside the triangle (touched ones: on or just inside).
    assert np.all(cov.bary[cov.center_covered] >= -1e-5)
    assert np.all(cov.bary[~cov.center_covered] > 0)
    np.testing.assert_allclose(cov.bary.sum(axis=1), 1.0, atol=1e-6)


def test_sliver_thinner_than_a_texel_still_gets_texels():
    sliver = np.array([[[0.1, 0.5], [0.9, 0.5], [0.9, 0.5004]]])
    cov = rasterize_uv(sliver, 32)
    assert cov.count > 0 and not cov.center_covered.all()


def test_overlap_degenerate_and_wrapped_triangles_are_reported():
    cov = rasterize_uv(np.concatenate([SQUARE, SQUARE[:1]]), 8)
    assert cov.overlap_texels >= 20  # the repeated triangle's interior texels
    degenerate = np.array([[[0.1, 0.1], [0.5, 0.5], [0.9, 0.9]]])
    cov = rasterize_uv(np.concatenate([SQUARE, degenerate]), 8)
    assert cov.degenerate_triangles == 1 and cov.count == 64
    shifted = rasterize_uv(SQUARE + [1.0, -2.0], 8)
    assert shifted.wrapped_triangles == 2
    np.testing.assert_array_equal(shifted.texel, rasterize_uv(SQUARE, 8).texel)


def test_smooth_normals_are_interpolated_and_unit():
    world = np.concatenate([SQUARE, np.zeros((2, 3, 1))], axis=2)
    n = np.array([[0, 0, 1], [1, 0, 1], [1, 0, 1]], float)
    normals = np.stack([n / np.linalg.norm(n, axis=1, keepdims=True)] * 2)
    rec = texel_receivers(rasterize_uv(SQUARE, 8), world, normals)
    np.testing.assert_allclose(np.linalg.norm(rec.normal, axis=1), 1.0, atol=1e-6)
    assert rec.normal[:, 0].min() >= 0 and rec.normal[:, 0].max() > 0.5


def test_texels_bound_their_light_by_the_face_where_the_shading_leans_away():
    """Texel receivers get the geometric normal vertex receivers get: the face's own where
    the interpolated shading normal is more than GEO_SPLIT_COS away from it (a smooth edge:
    Cycles drops light from below the face), the shading normal elsewhere."""
    from addon.core.receivers import GEO_SPLIT_COS

    world = np.concatenate([SQUARE, np.zeros((2, 3, 1))], axis=2)  # the plane z = 0
    n = np.array([[0, 0, 1], [1, 0, 0.2], [1, 0, 0.2]], float)  # leaning hard toward +x
    normals = np.stack([n / np.linalg.norm(n, axis=1, keepdims=True)] * 2)
    rec = texel_receivers(rasterize_uv(SQUARE, 16), world, normals)
    cos = rec.normal[:, 2]  # the face normal is +z
    apart = cos < GEO_SPLIT_COS
    assert apart.any() and (~apart).any()
    np.testing.assert_allclose(rec.geometric_normal[apart], [[0, 0, 1]] * int(apart.sum()),
                               atol=1e-6)
    np.testing.assert_allclose(rec.geometric_normal[~apart], rec.normal[~apart], atol=1e-6)


def test_margin_extends_without_touching_covered_texels():
    values = np.zeros((32, 32, 3), np.float32)
    filled = np.zeros((32, 32), bool)
    values[10, 12] = (1.0, 2.0, 3.0)
    filled[10, 12] = True
    values[20:, :] = 7.0  # not filled, out of reach: must stay
    out = extend_margin(values, filled, 3)
    np.testing.assert_array_equal(out[10, 12], (1.0, 2.0, 3.0))
    np.testing.assert_array_equal(out[7:14, 9:16], np.broadcast_to((1.0, 2.0, 3.0), (7, 7, 3)))
    assert np.all(out[6, :] == 0) and np.all(out[20:] == 7.0)
    np.testing.assert_array_equal(extend_margin(values, filled, 0), values)


def test_margin_averages_two_islands_where_they_meet():
    values = np.zeros((1, 9, 1), np.float32)
    filled = np.zeros((1, 9), bool)
    values[0, 0], values[0, 8] = 1.0, 3.0
    filled[0, 0] = filled[0, 8] = True
    out = extend_margin(values, filled, 4)[0, :, 0]
    np.testing.assert_allclose(out, [1, 1, 1, 1, 2, 3, 3, 3, 3])


def test_bad_sizes_are_clear_errors():
    with pytest.raises(ValueError, match="size"):
        rasterize_uv(SQUARE, 0)
    with pytest.raises(ValueError, match="uv"):
        rasterize_uv(np.full((1, 3, 2), np.nan), 8)


def test_edge_clearance_keeps_points_off_the_edges():
    """Points nearer an edge than the clearance move inside to it; the others do not move;
    the result stays barycentric; a clearance beyond the centroid's stops at the centroid."""
    from addon.core.texels import edge_clearance

    altitude = np.full((4, 3), 1.0)
    bary = np.array([[0.5, 0.5, 0.0], [0.2, 0.3, 0.5], [1.0, 0.0, 0.0], [0.4, 0.3, 0.3]])
    got = edge_clearance(bary, altitude, 0.1)
    np.testing.assert_allclose(got.sum(axis=1), 1.0)
    assert np.all(got >= 0.1 - 1e-12)
    np.testing.assert_allclose(got[1], bary[1])  # already 0.2 from every edge
    np.testing.assert_allclose(got[3], bary[3])
    np.testing.assert_allclose(edge_clearance(bary, altitude, 5.0), 1.0 / 3.0)


def test_uvs_far_outside_the_image_are_refused_quickly():
    """A UV map scaled by 1e4 (issue 14: the bake hung for minutes) is refused with the fix,
    before any texel is tested (the check sums the triangles' boxes)."""
    from addon.core.texels import UVTooLarge

    tri = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]) * 1e4
    with pytest.raises(UVTooLarge, match="Pack Islands"):
        rasterize_uv(tri, 256)
    rasterize_uv(tri / 1e4 * 3.0, 256)  # a few tiles of REPEAT still bake


def test_only_creases_and_boundaries_keep_texels_clear():
    """The diagonal of a flat quad and an edge between two triangles 10 degrees apart are no
    edges of the surface; a 90-degree fold, the boundary and an edge of three triangles are."""
    from addon.core.texels import smooth_shared_edges, triangle_frames

    quad = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]]],
                    np.float32)
    fold = np.array([[[1, 0, 0], [1, 0, 1], [1, 1, 0]]], np.float32)  # up from x = 1
    geometric, _ = triangle_frames(np.concatenate([quad, fold]))
    smooth = smooth_shared_edges(np.concatenate([quad, fold]), geometric)
    # edge k lies opposite corner k: the quad's diagonal is edge 1 of the first triangle,
    # edge 2 of the second; the fold meets the first triangle along its edge 0
    np.testing.assert_array_equal(smooth, [[False, True, False], [False, False, True],
                                           [False, False, False]])
    tilt = np.radians(10.0)
    bent = quad.copy()
    bent[1, 2] = [0, 1, np.sin(tilt)]  # the second triangle 10 degrees off the first's plane
    geometric, _ = triangle_frames(bent)
    assert smooth_shared_edges(bent, geometric)[0, 1]
    three = np.concatenate([quad, [[[0, 0, 0], [1, 1, 0], [0.5, 0.5, -1]]]]).astype(np.float32)
    geometric, _ = triangle_frames(three)
    assert not smooth_shared_edges(three, geometric).any()


def test_texels_of_a_fine_smooth_mesh_are_not_pulled_to_their_triangles_centroids():
    """A plane of 2 x 16^2 triangles baked at 64^2 with a clearance wider than the
    triangles: inside, every texel keeps its own point (its triangle's edges are all shared
    and flat); before, the clearance pulled each to its triangle's centroid."""
    n = 16
    g = np.linspace(0.0, 1.0, n + 1)
    i, j = [a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij")]

    def p(a, b):
        return np.stack([g[a], g[b], np.zeros(a.size)], 1)

    tri = np.concatenate([np.stack([p(i, j), p(i + 1, j), p(i + 1, j + 1)], 1),
                          np.stack([p(i, j), p(i + 1, j + 1), p(i, j + 1)], 1)])
    uv = tri[:, :, :2]
    coverage = rasterize_uv(uv, 64)
    normals = np.tile([0.0, 0.0, 1.0], (tri.shape[0], 3, 1))
    rec = texel_receivers(coverage, tri, normals, min_edge_distance=0.2)
    y, x = np.divmod(coverage.texel, 64)
    center = np.stack([(x + 0.5) / 64, (y + 0.5) / 64], 1)
    inside = np.all((center > 0.2) & (center < 0.8), axis=1)
    np.testing.assert_allclose(rec.position[inside, :2], center[inside], atol=1e-5)
    assert np.unique(np.round(rec.position[inside], 5), axis=0).shape[0] == inside.sum()
