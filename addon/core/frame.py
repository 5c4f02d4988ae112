"""The tangent frame of unit normals: the numpy twin of kernels/frame.h (one formula for the
gather's raster cubes and the direct light's sample sets).
"""

from __future__ import annotations

import numpy as np


def tangent_frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, b) completing unit normals `n` (..., 3) into right-handed orthonormal frames
    (Duff et al. 2017); the side is chosen by n.z >= 0, so n.z = -0.0 counts as +z, as in
    the kernels. Same shape and dtype as `n` (float64 for integer input)."""
    n = np.asarray(n)
    n = n if n.dtype.kind == "f" else n.astype(np.float64)
    s = np.where(n[..., 2] >= 0, 1.0, -1.0).astype(n.dtype)
    a = -1.0 / (s + n[..., 2])
    c = n[..., 0] * n[..., 1] * a
    t = np.stack([1.0 + s * n[..., 0] * n[..., 0] * a, s * c, -s * n[..., 0]], axis=-1)
    b = np.stack([c, s + n[..., 1] * n[..., 1] * a, -n[..., 1]], axis=-1)
    return t.astype(n.dtype), b.astype(n.dtype)


def unit_vectors(v: np.ndarray) -> np.ndarray:
    """`v` (..., 3) scaled to unit length (zero vectors stay zero)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)
