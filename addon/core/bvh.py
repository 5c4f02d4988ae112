"""Triangle BVH for shadow rays: flat node records plus triangles in tree order.

How it works
------------
The topology is the shared median-split kd-tree (`kdtree.build_kd_topology`) over triangle
centroids with leaves of at most `LEAF_SIZE` triangles; each node's box is the union of its
triangles' boxes (`kdtree.node_bounds`), so boxes of siblings may overlap (it is a BVH over
objects, not a spatial subdivision) and every triangle lives in exactly one leaf. Nodes keep the
kd-tree's level order with the two children of a node adjacent, so a node stores one index:
its first child (inner node) or its first triangle (leaf). `kernels/bvh.h` traverses it with a
bounded stack for any-hit occlusion queries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kdtree import build_kd_topology, node_bounds
from .records import BVH_NODE_DTYPE
from .scene import SceneArrays

LEAF_SIZE = 4



TWO_SIDED = 1.0
"""Value of a triangle row's v0.w that makes its back count as a front (bvh.h)."""


def two_sided_triangles(scene: SceneArrays) -> np.ndarray:
    """bool (T,): emissive triangles, which face both ways for the closest-hit query."""
    return np.any(scene.material_emission[scene.triangle_material] > 0, axis=1)


@dataclass(frozen=True)
class TriangleBVH:
    """Shadow-ray acceleration structure over a scene's triangles.

    - `nodes`: BVH_NODE_DTYPE (K,), level order, root = 0; K = 0 for a scene without triangles.
    - `triangles`: float32 (T, 3, 4), tree order: rows v0, e1 = v1 - v0, e2 = v2 - v0 (xyz; w pads
      each row to 16 bytes for aligned `float4` loads). Row v0's w is TWO_SIDED (1) for a
      triangle whose back counts as a front for the closest-hit query (emissive triangles:
      Cycles' emission shines from both sides, so their back is no closed shell's inside).
    - `triangle_order`: int64 (T,), tree order -> scene triangle index.
    - `depth`: int, number of levels (root alone = 1); the traversal stack needs fewer entries.
    """

    nodes: np.ndarray
    triangles: np.ndarray
    triangle_order: np.ndarray
    depth: int

    @property
    def node_count(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])

    @classmethod
    def build(cls, scene: SceneArrays) -> TriangleBVH:
        """Build from `scene.triangle_vertices` (zero-area triangles are kept: they never hit)."""
        verts = scene.triangle_vertices
        t = verts.shape[0]
        if t == 0:
            return cls(np.zeros(0, BVH_NODE_DTYPE), np.zeros((0, 3, 4), np.float32),
                       np.zeros(0, np.int64), 0)
        topo = build_kd_topology(verts.mean(axis=1, dtype=np.float64), leaf_size=LEAF_SIZE)
        tv = verts[topo.order]
        lo, hi = node_bounds(topo, tv.min(axis=1), tv.max(axis=1))
        nodes = np.zeros(topo.node_total, BVH_NODE_DTYPE)
        nodes["lo"] = lo
        nodes["hi"] = hi
        leaf = topo.is_leaf
        nodes["first"] = np.where(leaf, topo.node_begin, topo.node_first_child)
        nodes["count"] = np.where(leaf, topo.node_count, 0)
        tris = np.zeros((t, 3, 4), np.float32)
        tris[:, 0, :3] = tv[:, 0]
        # Edges from float64 differences, rounded once (the reference does the same).
        tv64 = tv.astype(np.float64)
        tris[:, 1, :3] = tv64[:, 1] - tv64[:, 0]
        tris[:, 2, :3] = tv64[:, 2] - tv64[:, 0]
        tris[:, 0, 3] = np.where(two_sided_triangles(scene)[topo.order], TWO_SIDED, 0.0)
        return cls(nodes, tris, topo.order.astype(np.int64), int(topo.node_level.max()) + 1)
