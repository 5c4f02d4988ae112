"""Brute-force ray casts against every triangle: the numpy twins of kernels/bvh.h's queries.

Slow and clear, float64 geometry, for the references of the kernels that trace rays
(direct_reference.py, raytraced_gather.py) and the tests that compare them on small scenes.
Triangles are float64 (T, 3, 3) rows v0, e1 = v1 - v0, e2 = v2 - v0 (`triangle_edges`).
"""

from __future__ import annotations

import numpy as np

from .direct import BVH_HIT_TIE, RAY_FAR
from .scene import SceneArrays


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def triangle_edges(scene: SceneArrays) -> np.ndarray:
    """The scene's triangles as float64 (T, 3, 3): v0, e1 = v1 - v0, e2 = v2 - v0 (what the
    brute-force ray casts here take)."""
    tv = scene.triangle_vertices.astype(np.float64)
    return np.stack([tv[:, 0], tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]], axis=1)


def ray_hits(org: np.ndarray, direction: np.ndarray, tris: np.ndarray):
    """Per chunk of rays: (start, t, det) with t float (n, T) the distance along
    org + t dir to each triangle (T, 3, 3: v0, e1, e2), inf for a miss or t <= 0, and det the
    Moller-Trumbore determinant (> 0: the ray meets the front). The twin of bvh_triangle_t."""
    v0, e1, e2 = (tris[None, :, k] for k in range(3))
    step = max(1, 2_000_000 // max(tris.shape[0], 1))
    for s in range(0, org.shape[0], step):
        o = org[s:s + step, None]
        d = direction[s:s + step, None]
        pv = np.cross(d, e2)
        det = _dot(e1, pv)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = o - v0
            u = _dot(tv, pv) * inv
            qv = np.cross(tv, e1)
            v = _dot(d, qv) * inv
            t = _dot(e2, qv) * inv
        ok = (det != 0) & (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1) & (t > 0)
        yield s, np.where(ok, t, np.inf), det


def any_hit(org: np.ndarray, direction: np.ndarray, tmax: np.ndarray,
              tris: np.ndarray) -> np.ndarray:
    """bool (R,): does any triangle (T, 3, 3: v0, e1, e2) block org + t dir, 0 < t < tmax?"""
    hit = np.zeros(org.shape[0], bool)
    if tris.shape[0] == 0:
        return hit
    for s, t, _det in ray_hits(org, direction, tris):
        hit[s:s + t.shape[0]] = (t < tmax[s:s + t.shape[0], None]).any(axis=1)
    return hit


def front_hit(org: np.ndarray, direction: np.ndarray, tmax: float,
               tris: np.ndarray) -> np.ndarray:
    """bool (R,): does org + t dir, 0 < t < tmax, meet some triangle on its front? (the twin of
    bvh_front_hit)"""
    hit = np.zeros(org.shape[0], bool)
    if tris.shape[0] == 0:
        return hit
    for s, t, det in ray_hits(org, direction, tris):
        hit[s:s + t.shape[0]] = ((t < tmax) & (det > 0)).any(axis=1)
    return hit


def nearest_hits(org: np.ndarray, direction: np.ndarray, tris: np.ndarray,
                 far: float = RAY_FAR, front_only: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nearest triangle (T, 3, 3: v0, e1, e2) along each ray org + t dir, 0 < t < `far`
    (brute force; `front_only`: of those met on their front): (index int64 (R,), -1 for no
    hit; t float (R,), inf for no hit; front bool (R,): met on its front side)."""
    n = org.shape[0]
    index, dist, front = np.full(n, -1, np.int64), np.full(n, np.inf), np.zeros(n, bool)
    if tris.shape[0] == 0:
        return index, dist, front
    for s, t, det in ray_hits(org, direction, tris):
        t = np.where((t < np.float32(far)) & ((det > 0) | (not front_only)), t, np.inf)
        nearest = np.argmin(t, axis=1)
        rows = np.arange(t.shape[0])
        hit = np.isfinite(t[rows, nearest])
        index[s:s + t.shape[0]] = np.where(hit, nearest, -1)
        dist[s:s + t.shape[0]] = t[rows, nearest]
        front[s:s + t.shape[0]] = hit & (det[rows, nearest] > 0)
    return index, dist, front


def first_facing(org: np.ndarray, direction: np.ndarray, tris: np.ndarray,
                  two_sided: np.ndarray, far: float = RAY_FAR) -> np.ndarray:
    """int (R,): 1 / -1 when the nearest triangle along org + t dir, 0 < t < `far`, is met on
    its front / back (a `two_sided` triangle, bool (T,), always on its front), 0 for no hit;
    a back within BVH_HIT_TIE of the nearest hit wins (the twin of bvh_first_facing)."""
    index, nearest, _ = nearest_hits(org, direction, tris, far)
    side = np.zeros(org.shape[0], np.int64)
    for s, t, det in ray_hits(org, direction, tris):
        t = np.where(t < np.float32(far), t, np.inf)
        tie = t <= nearest[s:s + t.shape[0], None] * (1.0 + BVH_HIT_TIE)
        back = tie & (det <= 0) & ~two_sided[None, :]
        side[s:s + t.shape[0]] = np.where(back.any(axis=1), -1, 1)
    return np.where(index >= 0, side, 0)
