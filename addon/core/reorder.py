"""Receiver reordering (the paper's section 3.1, docs/design.md section 5): similar receivers
in the same work-group.

Receivers with similar position and normal traverse nearly the same nodes, so a work-group of
them diverges less and shares memory traffic. The seed measures similarity as
S = w1 |p1 - p2| + w2 / (n1 . n2 + K); a kd-tree over (position, w * normal) groups by the same
two terms (`kdtree` method, the paper's), and a Morton curve over quantized position with the
normal's octant as the lowest bits is the cheap alternative (`morton`). Both return a
permutation `order` (dispatch order -> receiver index); results come back in dispatch order and
are scattered with `out[order] = result`.
"""

from __future__ import annotations

import numpy as np

from .kdtree import build_kd_topology, morton_code
from .settings import REORDER_METHODS as METHODS


def receiver_order(position: np.ndarray, normal: np.ndarray, method: str = "morton",
                   normal_weight: float = 0.3) -> np.ndarray:
    """Dispatch order of receivers, int64 (N,). `normal_weight` is per unit of scene diagonal."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    count = np.asarray(position).shape[0]
    if method == "none" or count < 2:
        return np.arange(count, dtype=np.int64)
    if method == "kdtree":
        p = np.asarray(position, np.float64)
        n = np.asarray(normal, np.float64)
        diag = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) or 1.0
        return build_kd_topology(np.concatenate([p, normal_weight * diag * n], axis=1),
                                 leaf_size=4).order
    # Float32 and one axis at a time: texel receivers of a 4096^2 image are 14M points, and
    # float64 (N, 3) temporaries cost more than the sort (7.7 s -> 3.3 s there).
    return np.argsort(morton_keys(position, normal))


MORTON_BITS = 19
"""Bits per axis of the receivers' Morton code: 3 * 19 plus the 3 octant bits fit in 64."""


def morton_keys(position: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """uint64 (N,): the Morton code of each position quantized to MORTON_BITS per axis over
    the points' bounding cube, shifted up by 3, with the normal's octant in the low 3 bits.
    Sorting by it puts receivers of one cell and facing alike next to each other."""
    p = np.asarray(position, np.float32)
    n = np.asarray(normal, np.float32)
    lo = p.min(axis=0).astype(np.float64)
    extent = float((p.max(axis=0).astype(np.float64) - lo).max())
    scale = np.float32((2**MORTON_BITS - 1) / max(extent, 1e-30))
    cells = np.empty(p.shape, np.uint32)
    for axis in range(3):
        cell = (p[:, axis] - np.float32(lo[axis])) * scale
        cells[:, axis] = np.clip(cell, 0, 2**MORTON_BITS - 1).astype(np.uint32)
    key = morton_code(cells) << np.uint64(3)
    for axis in range(3):
        key |= (n[:, axis] > 0).astype(np.uint64) << np.uint64(axis)
    return key
