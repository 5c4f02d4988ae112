"""The raster cube's geometry and size, the Python home of what kernels/raster.h draws into.

The cube is aligned with a receiver's tangent frame: the top face (+N, res x res pixels) and
the upper halves of the four side faces (res x res/2 each), 3 res^2 pixels. Per pixel: its
cosine-weighted solid angle (closed-form rectangle integrals; they sum to pi over the
hemisphere), its plain solid angle (sum 2 pi) and its center direction, which the kernels get
as one table (`pixel_table`); and the bytes of one `raster_cube` struct (`raster_cube_bytes`).
"""

from __future__ import annotations

import numpy as np


def _top_cos_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of 1 / (1 + a^2 + b^2)^2 (cosine-weighted solid angle, top face)."""
    sa, sb = np.sqrt(1 + a * a), np.sqrt(1 + b * b)
    return 0.5 * (a / sa * np.arctan(b / sa) + b / sb * np.arctan(a / sb))


def _side_cos_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of b / (1 + a^2 + b^2)^2 (cosine-weighted solid angle, side face)."""
    sb = np.sqrt(1 + b * b)
    return -np.arctan(a / sb) / (2 * sb)


def _solid_angle_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of 1 / (1 + a^2 + b^2)^(3/2) (solid angle on any face)."""
    return np.arctan(a * b / np.sqrt(1 + a * a + b * b))


def _rect(fn, a0, a1, b0, b1):
    return fn(a1, b1) - fn(a0, b1) - fn(a1, b0) + fn(a0, b0)


def pixel_bounds(res: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel in kernel order: face, a0, a1, b0, b1 (float64 arrays of length 3 res^2)."""
    if res % 2:
        raise ValueError(f"res: must be even, got {res}")
    d = 2.0 / res
    faces, a0, b0 = [], [], []
    for face in range(5):
        rows = res if face == 0 else res // 2
        bmin = -1.0 if face == 0 else 0.0
        j, i = np.meshgrid(np.arange(rows), np.arange(res), indexing="ij")
        faces.append(np.full(i.size, face))
        a0.append(-1.0 + i.reshape(-1) * d)
        b0.append(bmin + j.reshape(-1) * d)
    face = np.concatenate(faces)
    a0, b0 = np.concatenate(a0), np.concatenate(b0)
    return face, a0, a0 + d, b0, b0 + d


def pixel_weights(res: int) -> np.ndarray:
    """Exact cosine-weighted solid angle of each raster-cube pixel, float64 (3 res^2,)."""
    face, a0, a1, b0, b1 = pixel_bounds(res)
    top = _rect(_top_cos_integral, a0, a1, b0, b1)
    side = _rect(_side_cos_integral, a0, a1, b0, b1)
    return np.where(face == 0, top, side)


def pixel_directions(res: int) -> np.ndarray:
    """Unit direction of each raster-cube pixel's center in the receiver's local frame
    (x along T, y along B, z along N), float64 (3 res^2, 3)."""
    face, a0, a1, b0, b1 = pixel_bounds(res)
    a, b = 0.5 * (a0 + a1), 0.5 * (b0 + b1)
    one = np.ones_like(a)
    d = np.select([face[:, None] == k for k in range(5)],
                  [np.column_stack(c) for c in ((a, b, one), (one, a, b), (-one, a, b),
                                                (a, one, b), (a, -one, b))])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def pixel_of(res: int, u: np.ndarray) -> np.ndarray:
    """The raster-cube pixel (kernel order) each local direction u (float (n, 3), z along N)
    falls into; -1 below the horizon. The inverse of `pixel_directions`: a ray-traced
    estimate binned with it compares with the cube pixel by pixel."""
    u = np.asarray(u, np.float64)
    x, y, z = u[:, 0], u[:, 1], u[:, 2]
    # The face whose axis component is largest (the top face wins ties at its edges).
    axis = np.stack([z, x, -x, y, -y], axis=1)
    face = np.argmax(axis, axis=1)
    m = axis[np.arange(len(u)), face]
    a = np.select([face == 0, face <= 2], [x, y], x) / np.where(m > 0, m, 1.0)
    b = np.select([face == 0], [y], z) / np.where(m > 0, m, 1.0)
    d = 2.0 / res
    i = np.clip(np.floor((a + 1.0) / d), 0, res - 1).astype(np.int64)
    bmin = np.where(face == 0, -1.0, 0.0)
    rows = np.where(face == 0, res, res // 2)
    j = np.clip(np.floor((b - bmin) / d), 0, rows - 1).astype(np.int64)
    pixel = np.where(face == 0, i + res * j,
                     res * res + (face - 1) * res * (res // 2) + i + res * j)
    return np.where((z >= 0) & (m > 0), pixel, -1)


def pixel_table(res: int) -> np.ndarray:
    """What the kernels read as `pixel_weight`: the cosine-weighted solid angles, the solid
    angles, then the center directions (x, y, z per pixel). float32 (5 * 3 res^2,)."""
    return np.concatenate([pixel_weights(res), pixel_solid_angles(res),
                           pixel_directions(res).ravel()]).astype(np.float32)


def pixel_solid_angles(res: int) -> np.ndarray:
    """Exact solid angle of each raster-cube pixel, float64 (3 res^2,)."""
    _, a0, a1, b0, b1 = pixel_bounds(res)
    return _rect(_solid_angle_integral, a0, a1, b0, b1)


CUBE_DEPTHS_PER_PIXEL = 9
CUBE_VALUES_PER_PIXEL = 8
"""Per pixel of kernels/raster.h's raster_cube: 9 floats (the front range, the back layer's
nearest depth, the front layer's plane, that plane's coverage and whether the front faces the
receiver) and 8 values (front and back coverage and RGB), floats or, with `cube_half`, half
floats; the AO bake's cube (`occlusion`) keeps the 2 coverages only."""


def raster_cube_bytes(res: int, half: bool = False, parts: int = 1,
                      occlusion: bool = False) -> int:
    """sizeof(raster_cube) for raster resolution `res` (3 res^2 pixels), or of one of its
    `parts` (raster.h CUBE_PARTS: 3 res^2 / parts pixels and the part's first pixel), without
    colors for the AO bake (`occlusion`, raster.h PBGI_OCCLUSION): the __constant traversal
    keeps the cubes in global memory (checked against the C struct in tests)."""
    pixels = 3 * res * res // parts
    values = 2 if occlusion else CUBE_VALUES_PER_PIXEL
    per_pixel = 4 * CUBE_DEPTHS_PER_PIXEL + (2 if half else 4) * values
    return pixels * per_pixel + (4 if parts > 1 else 0)
