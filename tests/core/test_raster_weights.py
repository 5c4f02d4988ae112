"""Exact per-pixel weights of the raster cube (`addon.core.gather`, docs/design.md section 4).

The hemisphere cube is a top face (z = 1) plus four half side faces; `pixel_weights` are the
cosine-weighted solid angles (sum pi), `pixel_solid_angles` the plain ones (sum 2 pi). Each is
compared with a brute-force midpoint integration over the pixel, built from the 3-D directions
the reference raster uses (`RasterCube.face_direction`), not from the closed forms.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.gather_reference import RasterCube
from addon.core.raster_cube import (
    pixel_bounds,
    pixel_directions,
    pixel_of,
    pixel_solid_angles,
    pixel_weights,
)

RESOLUTIONS = [4, 6, 8, 10, 16]


def face_directions(face: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """RasterCube.face_direction for arrays of (a, b) (checked against it point by point)."""
    one = np.ones_like(a)
    cols = [(a, b, one), (one, a, b), (-one, a, b), (a, one, b), (a, -one, b)][face]
    d = np.stack(cols, axis=-1)
    for k in (0, a.size // 2, a.size - 1):
        np.testing.assert_array_equal(d[k], RasterCube.face_direction(face, a[k], b[k]))
    return d


def brute_force(res: int, sub: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """(cos-weighted solid angle, solid angle) per pixel by sub x sub midpoint integration of
    cos(theta) |d . n_face| / |d|^3 over the pixel's (a, b) rectangle."""
    face, a0, a1, b0, b1 = pixel_bounds(res)
    t = (np.arange(sub) + 0.5) / sub
    cosw, omega = np.empty(face.size), np.empty(face.size)
    for p in range(face.size):
        a = a0[p] + (a1[p] - a0[p]) * t
        b = b0[p] + (b1[p] - b0[p]) * t
        aa, bb = (x.reshape(-1) for x in np.meshgrid(a, b, indexing="ij"))
        d = face_directions(int(face[p]), aa, bb)
        axis = RasterCube.face_direction(int(face[p]), 0.0, 0.0)  # the face's unit normal
        r = np.linalg.norm(d, axis=1)
        dw = np.abs(d @ axis) / r**3 * (a1[p] - a0[p]) * (b1[p] - b0[p]) / sub**2
        cosw[p] = np.sum(d[:, 2] / r * dw)
        omega[p] = np.sum(dw)
    return cosw, omega


@pytest.mark.parametrize("res", RESOLUTIONS)
def test_sums(res):
    """Cosine-weighted weights sum to pi, solid angles to 2 pi (1e-9); 3 res^2 pixels."""
    w, o = pixel_weights(res), pixel_solid_angles(res)
    assert w.shape == o.shape == (3 * res * res,)
    assert w.sum() == pytest.approx(np.pi, abs=1e-9)
    assert o.sum() == pytest.approx(2 * np.pi, abs=1e-9)


@pytest.mark.parametrize("res", [4, 6, 8, 10])
def test_each_pixel_matches_brute_force(res):
    """Every pixel's weight and solid angle match midpoint integration (relative 1e-4)."""
    cosw, omega = brute_force(res)
    np.testing.assert_allclose(pixel_weights(res), cosw, rtol=1e-4)
    np.testing.assert_allclose(pixel_solid_angles(res), omega, rtol=1e-4)


def test_each_pixel_matches_brute_force_fine():
    """res 16 as well, with fewer sub-samples (pixels are smaller)."""
    cosw, omega = brute_force(16, sub=16)
    np.testing.assert_allclose(pixel_weights(16), cosw, rtol=1e-4)
    np.testing.assert_allclose(pixel_solid_angles(16), omega, rtol=1e-4)


@pytest.mark.parametrize("res", RESOLUTIONS)
def test_layout(res):
    """Kernel pixel order: face 0 = top (res x res rows from b = -1), faces 1..4 = half side
    faces (res / 2 rows from b = 0), i fastest, pixel edge 2 / res; the index matches
    RasterCube.pixel."""
    face, a0, a1, b0, b1 = pixel_bounds(res)
    assert np.array_equal(np.bincount(face), [res * res] + [res * res // 2] * 4)
    np.testing.assert_allclose(a1 - a0, 2 / res)
    np.testing.assert_allclose(b1 - b0, 2 / res)
    assert a0.min() == -1 and a1.max() == pytest.approx(1)
    assert b0[face == 0].min() == -1 and b0[face > 0].min() == 0
    assert np.all(b1[face > 0] <= 1 + 1e-12)
    rc = RasterCube(res)
    d = 2 / res
    for p in range(face.size):
        bmin = -1.0 if face[p] == 0 else 0.0
        i = int(round((a0[p] + 1) / d))
        j = int(round((b0[p] - bmin) / d))
        assert rc.pixel(int(face[p]), i, j) == p


@pytest.mark.parametrize("res", RESOLUTIONS)
def test_positive_and_symmetric(res):
    """Weights are positive; the four side faces are identical and mirror-symmetric in a; the
    top face is invariant under the cube's 4-fold rotation about the normal and mirrors."""
    for values in (pixel_weights(res), pixel_solid_angles(res)):
        assert np.all(values > 0)
        top = values[:res * res].reshape(res, res)  # [j (b), i (a)]
        sides = values[res * res:].reshape(4, res // 2, res)
        np.testing.assert_allclose(np.rot90(top), top, rtol=1e-12)
        np.testing.assert_allclose(top.T, top, rtol=1e-12)
        np.testing.assert_allclose(top[:, ::-1], top, rtol=1e-12)
        for k in range(1, 4):
            np.testing.assert_allclose(sides[k], sides[0], rtol=1e-12)
        np.testing.assert_allclose(sides[:, :, ::-1], sides, rtol=1e-12)
    w = pixel_weights(res)
    top = w[:res * res].reshape(res, res)
    assert top[res // 2, res // 2] == pytest.approx(top.max(), rel=1e-12)  # most straight up
    sides = w[res * res:].reshape(4, res // 2, res)
    assert np.all(sides[0][0] < sides[0][-1])  # the row at the horizon has the least


@pytest.mark.parametrize("res", [3, 5, 7, 9])
def test_odd_resolution_raises(res):
    """An odd resolution cannot split the side faces in half: ValueError naming res."""
    for fn in (pixel_bounds, pixel_weights, pixel_solid_angles):
        with pytest.raises(ValueError, match="res"):
            fn(res)


@pytest.mark.parametrize("res", RESOLUTIONS)
def test_pixel_of_inverts_pixel_directions(res):
    """`pixel_of` maps each pixel's center direction back to that pixel, and random
    directions into the pixel whose bounds hold their face coordinates."""
    assert np.array_equal(pixel_of(res, pixel_directions(res)), np.arange(3 * res * res))
    rng = np.random.default_rng(res)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pixel = pixel_of(res, u)
    assert np.array_equal(pixel < 0, u[:, 2] < 0)
    face, a0, a1, b0, b1 = pixel_bounds(res)
    for k in np.flatnonzero(pixel >= 0)[:500]:
        p = pixel[k]
        m, a, b = RasterCube.face_coords(int(face[p]), u[k])
        assert m > 0 and a0[p] - 1e-9 <= a <= a1[p] + 1e-9 and b0[p] - 1e-9 <= b <= b1[p] + 1e-9
