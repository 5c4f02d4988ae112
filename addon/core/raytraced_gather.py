"""What the gather estimates, by brute-force ray tracing instead of the cluster tree.

A second, independent answer beside the numpy twin (`gather_reference.py`): the same surfel
radiance seen along cosine-distributed rays against the triangles
(`tests/bench/gather_vs_raytrace.py` compares the two at chosen points).
"""

from __future__ import annotations

import numpy as np

from .direct_reference import cosine_hemisphere
from .ray_reference import nearest_hits, triangle_edges
from .scene import SceneArrays
from .surfels import Surfels

RAY_OFFSET = 1e-4  # ray origins this far along the normal


def raytraced_gather(scene: SceneArrays, surfels: Surfels, radiance: np.ndarray,
                     point: np.ndarray, normal: np.ndarray, count: int = 20000,
                     seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """What the gather estimates, by brute-force ray tracing instead of the cluster tree:
    E / pi at `point` (float64 (3,)) with unit `normal`, from `count` cosine-distributed rays
    against the scene's triangles. A ray that meets a triangle's front takes the radiance
    (float (S, 3), surfel order) of the nearest surfel of that triangle; a back face gives 0,
    an emitter's backward twin its emission. Returns (float64 (3,), float64 (count, 6): each
    ray's direction and radiance)."""
    rng = np.random.default_rng(seed)
    normal = np.asarray(normal, np.float64)
    d = cosine_hemisphere(normal[None], rng.random((1, count, 2)))[0]
    tris = triangle_edges(scene)
    org = np.broadcast_to(point + RAY_OFFSET * normal, d.shape)
    index, t, front = nearest_hits(org, d, tris)
    hit_point = org + d * np.where(index >= 0, t, 0.0)[:, None]
    value = np.zeros((count, 3))
    order = np.argsort(surfels.triangle, kind="stable")
    starts = np.searchsorted(surfels.triangle[order], np.arange(scene.triangle_count + 1))
    twin = surfels.twin if surfels.twin is not None else np.zeros(surfels.count, bool)
    hit_tris = np.unique(index[index >= 0])
    # A small triangle merged into a neighbor's surfel has none of its own: its candidates
    # are the surfels nearest to its centroid.
    orphan = hit_tris[starts[hit_tris + 1] == starts[hit_tris]]
    nearest_to = {}
    centroid = tris[orphan, 0] + (tris[orphan, 1] + tris[orphan, 2]) / 3.0
    for s in range(0, len(orphan), 64):
        d2 = np.sum((centroid[s:s + 64, None] - surfels.position[None]) ** 2, axis=2)
        near = np.argpartition(d2, min(16, surfels.count - 1), axis=1)[:, :16]
        nearest_to.update(zip(orphan[s:s + 64].tolist(), near))
    for k in np.flatnonzero(index >= 0):
        tri = int(index[k])
        rows = nearest_to.get(tri)
        if rows is None:
            rows = order[starts[tri]:starts[tri + 1]]
        side = rows[twin[rows] != front[k]]  # front hits: the surfels; back hits: the twins
        if side.size == 0:
            continue
        nearest = side[np.argmin(np.sum((surfels.position[side] - hit_point[k]) ** 2, axis=1))]
        value[k] = radiance[nearest]
    return value.mean(axis=0), np.column_stack([d, value])
