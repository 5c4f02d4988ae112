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

from .kdtree import build_kd_topology, spread_bits
from .settings import REORDER_METHODS as METHODS


def receiver_order(position: np.ndarray, normal: np.ndarray, method: str = "kdtree",
                   normal_weight: float = 0.3) -> np.ndarray:
    """Dispatch order of receivers, int64 (N,). `normal_weight` is per unit of scene diagonal."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    p = np.asarray(position, np.float64)
    n = np.asarray(normal, np.float64)
    count = p.shape[0]
    if method == "none" or count < 2:
        return np.arange(count, dtype=np.int64)
    lo, hi = p.min(axis=0), p.max(axis=0)
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    if method == "kdtree":
        return build_kd_topology(np.concatenate([p, normal_weight * diag * n], axis=1),
                                 leaf_size=4).order
    q = np.floor((p - lo) / max(float((hi - lo).max()), 1e-30) * (2**19 - 1)).astype(np.int64)
    code = (spread_bits(q[:, 0]) | (spread_bits(q[:, 1]) << np.uint64(1))
            | (spread_bits(q[:, 2]) << np.uint64(2)))
    octant = ((n[:, 0] > 0).astype(np.uint64) | ((n[:, 1] > 0).astype(np.uint64) << np.uint64(1))
              | ((n[:, 2] > 0).astype(np.uint64) << np.uint64(2)))
    return np.argsort((code << np.uint64(3)) | octant, kind="stable")
