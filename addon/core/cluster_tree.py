"""The cluster tree over surfels, with spherical-harmonic summaries.

How it works
------------
1. Topology: a median-split kd-tree over surfel centers (`kdtree.build_kd_topology`), leaves
   of at most 8 surfels, nodes in level order with the two children of a node adjacent.
   Surfels are permuted into tree order so each node owns a contiguous range.
2. Geometry per node: the bounding box of its disks (center +- radius, and the corners of
   the triangle pieces they stand for), its area-weighted
   center, and the SH of its projected area A(w) = sum_i A_i max(0, n_i . w), where w points
   from the node toward the viewer, plus the area vector sum_i A_i n_i. A band-2 clamped
   cosine overshoots by 6% at its peak and undershoots at grazing angles; evaluating the node's
   dominant lobe (the area vector) exactly and SH only for the rest (`sh.eval_lobe_corrected`)
   makes flat clusters exact. These never change.
3. Power per node: the SH of P(w) = sum_i B_i A_i max(0, n_i . w) per RGB channel, with B_i the
   surfel's outgoing radiance, and its power vector, evaluated the same way. Both are linear in
   the surfels, so a parent is the sum of its children and `node_power()` recomputes all of
   them from new radiances; the bounce loop calls it once per bounce
   with the topology unchanged (leaf sums, then children into parents, `reduce_to_nodes`).

Seen from a viewer at distance r in direction w, a node covers the solid angle A(w) / r^2 and
has radiance P(w) / A(w).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .kdtree import KdTopology, build_kd_topology, node_bounds, node_parents, reduce_to_nodes
from .records import NODE_DTYPE, SURFEL_DTYPE, SURFEL_TRIANGLE, SURFEL_TWO_SIDED
from .scene import robust_size
from .sh import clamped_cosine_sh
from .surfels import Surfels

LEAF_SIZE = 8
NORMAL_WEIGHT = 0.5  # normal-space extent per unit of scene size (robust_size), for the splits


@dataclass(frozen=True)
class ClusterTree:
    """Flat node array plus the surfel permutation.

    - `nodes`: NODE_DTYPE (K,), level order; node 0 is the root.
    - `surfels`: SURFEL_DTYPE (S,), in tree order.
    - `surfel_order`: int64 (S,), tree order -> surfel order (`Surfels` index).
    - `surfel_sh`: float32 (S, 9), each surfel's projected-area SH, tree order.
    - `topology`: the `KdTopology` the nodes came from.
    """

    nodes: np.ndarray
    surfels: np.ndarray
    surfel_order: np.ndarray
    surfel_sh: np.ndarray
    topology: KdTopology

    @property
    def node_count(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def depth(self) -> int:
        return int(self.topology.node_level.max()) + 1 if self.node_count else 0

    def node_power(self, surfel_radiance: np.ndarray) -> np.ndarray:
        """Power terms per node, float32 (K, 3, POWER_TERMS) [node, rgb, term]: the SH of
        emitted power (9), then the power vector sum_i B_i A_i n_i (3).

        `surfel_radiance`: float (S, 3) outgoing radiance in *surfel order*.
        """
        rad = np.asarray(surfel_radiance, np.float32)[self.surfel_order]
        per_surfel = rad[:, :, None] * self._power_terms[:, None, :]  # float32 (S, 3, 12)
        return reduce_to_nodes(self.topology, per_surfel).astype(np.float32)

    @cached_property
    def _power_terms(self) -> np.ndarray:
        """float32 (S, 12), tree order: each surfel's SH (9) and area vector (3), the terms
        its radiance multiplies in `node_power` (computed once per tree)."""
        return np.concatenate([self.surfel_sh, self.surfels["normal"] *
                               self.surfels["area"][:, None]], axis=1).astype(np.float32)


def build_cluster_tree(surfels: Surfels, leaf_size: int = LEAF_SIZE) -> ClusterTree:
    """Build the tree over `surfels` (see the module docstring)."""
    if surfels.count == 0:
        raise ValueError("build_cluster_tree: no surfels (the scene has no surface area)")
    # Split on normals too (the paper: similarity of position and normal): clusters at a corner of
    # two walls would mix two lobes, which band-2 SH approximates poorly; flat clusters have
    # one lobe, which the area vector evaluates exactly.
    normal_weight = NORMAL_WEIGHT * robust_size(surfels.position,
                                                float(surfels.area.sum(dtype=np.float64)))
    topo = build_kd_topology(np.concatenate(
        [surfels.position, normal_weight * surfels.normal], axis=1), leaf_size)
    order = topo.order
    pos = surfels.position[order].astype(np.float64)
    nrm = surfels.normal[order].astype(np.float64)
    area = surfels.area[order].astype(np.float64)
    radius = np.sqrt(area / np.pi)

    rec = np.zeros(order.shape[0], SURFEL_DTYPE)
    rec["position"] = pos
    rec["normal"] = nrm
    rec["area"] = area
    rec["radius"] = radius
    if surfels.piece is not None:
        piece = surfels.piece[order].astype(np.float64)
        is_triangle = surfels.is_piece[order]
        rec["flags"] |= np.where(is_triangle, SURFEL_TRIANGLE, 0)
        rec["v0"] = np.where(is_triangle[:, None], piece[:, 0], pos)
        rec["e1"] = np.where(is_triangle[:, None], piece[:, 1] - piece[:, 0], 0.0)
        rec["e2"] = np.where(is_triangle[:, None], piece[:, 2] - piece[:, 0], 0.0)

    two_sided = (np.any(surfels.emission[order] > 0, axis=1) if surfels.twin is not None
                 else np.zeros(order.shape[0], bool))  # emitters paired with their twins
    rec["flags"] |= np.where(two_sided, SURFEL_TWO_SIDED, 0)
    # Coverage (projected area) leaves out backward twins: the two-sided area of the surfel they
    # copy already covers both sides. Their power counts (node_power uses surfel_sh).
    covers = area if surfels.twin is None else np.where(surfels.twin[order], 0.0, area)
    unit_sh = clamped_cosine_sh(nrm, np.ones_like(area))  # linear in the area: one basis pass
    sh = unit_sh * area[:, None]
    low, high = pos - radius[:, None], pos + radius[:, None]
    if surfels.piece is not None and np.any(is_triangle):
        # A sliver piece reaches past its disk: the box holds the piece's corners too.
        corners = np.where(is_triangle[:, None, None], piece, pos[:, None, :])
        # Three corners: elementwise min/max (a reduction over a length-3 axis is slower).
        low = np.minimum(low, np.minimum(np.minimum(corners[:, 0], corners[:, 1]), corners[:, 2]))
        high = np.maximum(high, np.maximum(np.maximum(corners[:, 0], corners[:, 1]),
                                           corners[:, 2]))
    lo, hi = node_bounds(topo, low, high)
    node_area = reduce_to_nodes(topo, area)
    center = reduce_to_nodes(topo, pos * area[:, None]) / np.maximum(node_area, 1e-30)[:, None]

    nodes = np.zeros(topo.node_total, NODE_DTYPE)
    nodes["lo"] = lo
    nodes["hi"] = hi
    nodes["center"] = center
    nodes["first_child"] = topo.node_first_child
    nodes["surfel_begin"] = topo.node_begin
    nodes["surfel_count"] = topo.node_count
    nodes["sh_area"] = reduce_to_nodes(topo, unit_sh * covers[:, None])
    nodes["area_vector"] = reduce_to_nodes(topo, nrm * covers[:, None])
    return ClusterTree(nodes=nodes, surfels=rec, surfel_order=order,
                       surfel_sh=sh.astype(np.float32), topology=topo)


COHERENT_LEAF = 0.95
"""A leaf whose surfels' area vector is at least this fraction of their area is flat enough to
stand for all of them in a bounce gather (`bounce_points`)."""


MIXED_OPEN = 0.01
"""A leaf whose surfels' openness spans more than this gathers at each surfel (bounce_points)."""


def bounce_points(tree: ClusterTree, surfel_open: np.ndarray | None = None,
                  group_size: int = LEAF_SIZE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the bounce gathers run: one point per flat leaf (its area-weighted center and mean
    normal), every surfel of the other leaves. Indirect light varies slowly across a leaf of 8
    neighboring surfels that face the same way, so this gathers about 1/8 as often.
    `surfel_open` (float (S,), surfel order; enclosure.py's openness): a leaf whose surfels
    differ in it straddles a shell's boundary (a wall half behind a light panel), across which
    light is not smooth, so it gathers at every surfel too.

    `group_size` above the leaf size: the flat nodes of at most that many surfels (the
    largest such nodes) gather once for all of them, and the leaves of the other nodes as
    above (light bounced twice or more is smoother still).

    Returns position float32 (P, 3), normal float32 (P, 3) and `surfel_point` int64 (S,), the
    point whose value each surfel (surfel order) takes.
    """
    nodes, topo = tree.nodes, tree.topology
    leaves = np.flatnonzero(topo.is_leaf & (topo.node_count > 0))
    if group_size > LEAF_SIZE:
        parent = node_parents(topo.node_first_child)
        parent_count = np.where(parent >= 0, topo.node_count[np.maximum(parent, 0)],
                                np.iinfo(np.int64).max)
        groups = np.flatnonzero((topo.node_count > 0) & (topo.node_count <= group_size)
                                & (parent_count > group_size) & ~topo.is_leaf)
        flat_group = _flat(nodes, groups) & _same_openness(tree, surfel_open, groups)
        groups = groups[flat_group]
        # Leaves inside a flat group are its; the others stay leaves.
        in_group = np.zeros(tree.surfels.shape[0], bool)
        in_group[np.repeat(topo.node_begin[groups], topo.node_count[groups])
                 + _ranks(topo.node_count[groups])] = True
        leaves = leaves[~in_group[topo.node_begin[leaves]]]
        leaves = np.concatenate([groups, leaves])
    vec = nodes["area_vector"][leaves].astype(np.float64)
    vlen = np.linalg.norm(vec, axis=1)
    flat = _flat(nodes, leaves) & _same_openness(tree, surfel_open, leaves)
    begin, count = topo.node_begin[leaves], topo.node_count[leaves]
    # Flat leaves: one point each. Others: one point per surfel.
    flat_pos = nodes["center"][leaves[flat]].astype(np.float64)
    flat_nrm = vec[flat] / vlen[flat, None]
    loose = np.concatenate([np.arange(b, b + c) for b, c in zip(begin[~flat], count[~flat])]
                           ) if np.any(~flat) else np.zeros(0, np.int64)
    loose_pos = tree.surfels["position"][loose].astype(np.float64)
    loose_nrm = tree.surfels["normal"][loose].astype(np.float64)
    position = np.concatenate([flat_pos, loose_pos]).astype(np.float32)
    normal = np.concatenate([flat_nrm, loose_nrm]).astype(np.float32)
    point_of_tree_slot = np.empty(tree.surfels.shape[0], np.int64)
    point_of_tree_slot[np.repeat(begin[flat], count[flat]) + _ranks(count[flat])] = np.repeat(
        np.arange(int(flat.sum())), count[flat])
    point_of_tree_slot[loose] = int(flat.sum()) + np.arange(loose.shape[0])
    surfel_point = np.empty_like(point_of_tree_slot)
    surfel_point[tree.surfel_order] = point_of_tree_slot
    return position, normal, surfel_point


def node_area(nodes: np.ndarray, which=slice(None)):
    """The surfel area of the nodes `which` (NODE_DTYPE records) in float64, from the band-0
    term of their projected-area SH (sh_area[0] = pi Y00 A)."""
    return np.asarray(nodes["sh_area"][which, 0], np.float64) / (np.pi * 0.28209479177387814)


def _flat(nodes: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Whether each node of `which` faces one way (area vector >= COHERENT_LEAF x area)."""
    area = nodes["sh_area"][which, 0] / (np.pi * 0.28209479177387814)
    vlen = np.linalg.norm(nodes["area_vector"][which].astype(np.float64), axis=1)
    return vlen >= COHERENT_LEAF * np.maximum(area, 1e-30)


def _same_openness(tree: ClusterTree, surfel_open: np.ndarray | None,
                   which: np.ndarray) -> np.ndarray:
    """Whether the surfels of each node of `which` agree in openness (within MIXED_OPEN)."""
    if surfel_open is None:
        return np.ones(which.shape[0], bool)
    topo = tree.topology
    begin, count = topo.node_begin[which], topo.node_count[which]
    slot_open = np.asarray(surfel_open, np.float64)[tree.surfel_order]
    node_of = np.repeat(np.arange(which.size), count)
    values = slot_open[np.repeat(begin, count) + _ranks(count)]
    lo, hi = np.full(which.size, np.inf), np.full(which.size, -np.inf)
    np.minimum.at(lo, node_of, values)
    np.maximum.at(hi, node_of, values)
    return hi - lo <= MIXED_OPEN


def _ranks(counts: np.ndarray) -> np.ndarray:
    """0..c-1 for each count c, concatenated."""
    total = int(counts.sum())
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    return np.arange(total) - starts
