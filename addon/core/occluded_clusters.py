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

Objects standing on a flat cluster (boxes on a floor) hide part of it from a viewer above it,
at a grazing angle most of it; splatted whole, the cluster shows all of its floor, in the same
depth range as the boxes, and the raster cube adds both up (the clutter room's walls saw the
lit floor past the boxes at 1.16-1.24x of Cycles). So across each flat node, CLUTTER_LIFT_RADII
off its plane on the side it faces, four lines along each of its two in-plane axes, reaching
twice its half extent from its center (objects beside it share its depth range too), are
traced: one blocked, the node and every node above it are cluttered (NODE_CLUTTERED), and the
gather splats them only when smaller (CLUTTERED_SPHERE_FACTOR): their pieces, in depth ranges
of their own, go behind the boxes in the raster cube. Walls standing on a floor clutter it
too (a room's edges: the floor and the walls meet there, splatted in one depth range).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .bvh import TriangleBVH
from .cluster_tree import ClusterTree, node_area
from .direct import segment_blocked
from .gather_rules import FLAT_CLUSTER
from .kdtree import node_parents
from .records import NODE_CLUTTERED, NODE_SEPARATED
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


CLUTTER_LIFT_RADII = 1.0
"""The lines across a flat node are traced this many surfel radii above its plane: what
stands taller on it clutters it."""
CLUTTER_REACH = 2.0
"""The lines reach this many of the node's half extents from its center: objects standing
beside it within its own size count (their splats share its depth range too)."""
CLUTTER_LINES = (-0.75, -0.25, 0.25, 0.75)
"""Where the traced lines cross the node along each in-plane axis, as fractions of its half
extent across."""


def occluder_flags(rt, scene: SceneArrays, tree: ClusterTree, radius: float,
                   bvh: TriangleBVH | None, cancel: Callable[[], bool] | None = None
                   ) -> np.ndarray:
    """int32 (K,): NODE_SEPARATED | NODE_CLUTTERED bits of `tree`'s nodes (the module
    docstring). `radius`: the surfel radius."""
    flags = np.zeros(tree.node_count, np.int32)
    flags[separated_nodes(rt, scene, tree, radius, bvh, cancel)] |= NODE_SEPARATED
    flags[cluttered_nodes(rt, scene, tree, radius, bvh, cancel)] |= NODE_CLUTTERED
    return flags


def _with_ancestors(tree: ClusterTree, marked: np.ndarray) -> np.ndarray:
    """`marked` (bool (K,)) and every node above a marked one (level order: children after
    parents)."""
    marked = marked.copy()
    parent = node_parents(tree.nodes["first_child"].astype(np.int64))
    for level in range(int(tree.topology.node_level.max()), 0, -1):
        at = np.flatnonzero((tree.topology.node_level == level) & marked)
        marked[parent[at]] = True
    return marked


def _flat_units(nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(flat bool (K,), unit area vector float64 (K, 3)): the nodes drawn on their plane."""
    area = node_area(nodes)
    vec = nodes["area_vector"].astype(np.float64)
    vlen = np.linalg.norm(vec, axis=1)
    return vlen >= FLAT_SHARE * np.maximum(area, 1e-30), vec / np.maximum(vlen, 1e-30)[:, None]


def cluttered_nodes(rt, scene: SceneArrays, tree: ClusterTree, radius: float,
                    bvh: TriangleBVH | None, cancel: Callable[[], bool] | None = None
                    ) -> np.ndarray:
    """bool (K,): the nodes of `tree` with objects standing on a flat node among them (the
    module docstring). `radius`: the surfel radius."""
    nodes = tree.nodes
    flat, unit = _flat_units(nodes)
    at = np.flatnonzero(flat)
    n = unit[at]
    # Two in-plane axes per node, then CLUTTER_LINES lines along each, CLUTTER_REACH long.
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = np.cross(n, t1)
    half = 0.5 * (nodes["hi"][at] - nodes["lo"][at]).astype(np.float64)
    mid = (0.5 * (nodes["hi"][at] + nodes["lo"][at]).astype(np.float64)
           + CLUTTER_LIFT_RADII * radius * n)
    starts, ends = [], []
    for t, across in ((t1, t2), (t2, t1)):
        reach = CLUTTER_REACH * np.einsum("ij,ij->i", np.abs(t), half)[:, None]
        side = np.einsum("ij,ij->i", np.abs(across), half)[:, None]
        for offset in CLUTTER_LINES:
            center = mid + offset * side * across
            starts.append(center - reach * t)
            ends.append(center + reach * t)
    blocked = segment_blocked(rt, scene, np.concatenate(starts), np.concatenate(ends),
                              bvh=bvh, cancel=cancel).reshape(len(starts), -1).any(axis=0)
    marked = np.zeros(tree.node_count, bool)
    marked[at[blocked]] = True
    return _with_ancestors(tree, marked)


def separated_nodes(rt, scene: SceneArrays, tree: ClusterTree, radius: float,
                    bvh: TriangleBVH | None, cancel: Callable[[], bool] | None = None
                    ) -> np.ndarray:
    """bool (K,): the nodes of `tree` that hold parts of a plane an occluder separates (see
    the module docstring). `radius`: the surfel radius."""
    nodes = tree.nodes
    fc = nodes["first_child"].astype(np.int64)
    inner = np.flatnonzero(fc >= 0)
    flat, unit = _flat_units(nodes)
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
    # A node holding a separated one is.
    separated = _with_ancestors(tree, separated)
    # Small nodes stay splattable (MIN_RADII).
    return separated & (np.linalg.norm(half, axis=1) >= MIN_RADII * radius)
