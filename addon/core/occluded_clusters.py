"""Clusters whose parts an occluder separates: never drawn as one splat.

A flat cluster of a floor or a ceiling that runs under a wall standing on it holds the surface
on both sides of the wall. Splatted whole, its power (the sum of both sides) shines on the
dim side from the lit side: seen from a room beside a lit one, the ceiling's clusters along
the wall between them carried the lit room's hot spot into the dim room. So, per inner node
whose two children are both flat and lie on one plane, the segment between the children's
centers, lifted a little off the plane on its lit side, is traced against the scene: blocked,
the node is separated, and so is every node above it (it holds the separated parts too).
The traversal then opens such nodes instead of splatting them (their children are drawn on
their own, each on its side of the wall, where the raster cube's depth rules sort them).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .bvh import TriangleBVH
from .cluster_tree import ClusterTree, node_area
from .direct import segment_blocked
from .gather_rules import FLAT_CLUSTER
from .kdtree import node_parents
from .scene import SceneArrays

FLAT_SHARE = FLAT_CLUSTER
"""A node counts as flat when |area vector| >= FLAT_SHARE x its area, as the gather draws it."""
SAME_PLANE_COS = 0.99
"""Both children's planes this parallel ..."""
PLANE_RADII = 2.0
"""... each child's box at most this many surfel radii thick along the normal, their centers
as level: one plane. The segment between their centers is then ..."""
LIFT_RADII = 0.5
"""... lifted this many surfel radii off the plane, on the side it faces."""


MIN_RADII = 16.0
"""Only nodes whose box's half diagonal is at least this many surfel radii are opened: the
smaller ones are many (every level down to the leaves, along every wall line). Opening them
all made the later bounces' coarse gathers visit 2,389 nodes a point instead of 1,094 in the
suite's interior (1,526 with this limit; the final gather 2,597 -> 2,702), for 4.54% there
against 4.76% with it; what they leave is a strip of a few radii along the wall."""


def separated_nodes(rt, scene: SceneArrays, tree: ClusterTree, radius: float,
                    bvh: TriangleBVH | None, cancel: Callable[[], bool] | None = None
                    ) -> np.ndarray:
    """bool (K,): the nodes of `tree` that hold parts of a plane an occluder separates (see
    the module docstring). `radius`: the surfel radius."""
    nodes = tree.nodes
    fc = nodes["first_child"].astype(np.int64)
    inner = np.flatnonzero(fc >= 0)
    area = node_area(nodes)
    vec = nodes["area_vector"].astype(np.float64)
    vlen = np.linalg.norm(vec, axis=1)
    flat = vlen >= FLAT_SHARE * np.maximum(area, 1e-30)
    unit = vec / np.maximum(vlen, 1e-30)[:, None]
    c0, c1 = fc[inner], fc[inner] + 1
    parallel = flat[c0] & flat[c1] & (np.einsum("ij,ij->i", unit[c0], unit[c1])
                                      > SAME_PLANE_COS)
    a, b = c0[parallel], c1[parallel]
    n = unit[a] + unit[b]
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-30)[:, None]
    center = nodes["center"].astype(np.float64)
    # One plane, not two parallel ones (a floor and a wall's top): each child's box thin
    # along the normal, their centers level.
    half = 0.5 * (nodes["hi"] - nodes["lo"]).astype(np.float64)
    thick = PLANE_RADII * radius
    coplanar = ((np.einsum("ij,ij->i", np.abs(n), half[a]) <= thick)
                & (np.einsum("ij,ij->i", np.abs(n), half[b]) <= thick)
                & (np.abs(np.einsum("ij,ij->i", n, center[b] - center[a])) <= thick))
    which, a, b, n = inner[parallel][coplanar], a[coplanar], b[coplanar], n[coplanar]
    lift = LIFT_RADII * radius
    start = center[a] + lift * n
    end = center[b] + lift * n
    blocked = segment_blocked(rt, scene, start, end, bvh=bvh, cancel=cancel)
    separated = np.zeros(tree.node_count, bool)
    separated[which[blocked]] = True
    # Bottom up (level order: children after parents): a node holding a separated one is.
    parent = node_parents(fc)
    for level in range(int(tree.topology.node_level.max()), 0, -1):
        at = np.flatnonzero((tree.topology.node_level == level) & separated)
        separated[parent[at]] = True
    # Small nodes stay splattable (MIN_RADII).
    return separated & (np.linalg.norm(half, axis=1) >= MIN_RADII * radius)
