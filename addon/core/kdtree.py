"""Balanced kd-tree topology over points, built level by level with numpy.

How it works
------------
Every node owns a contiguous range of a permutation of the input points ("tree order"). The
root owns all of them. Level by level, each node whose range holds more than `leaf_size`
points is split in two halves by count (the left half gets the larger half when odd): its points
are sorted along the longest axis of their bounding box, so the split is a median split of a
kd-tree. All nodes of one level are sorted in one `np.lexsort` (key: node, then coordinate), so
the build costs O(n log n) per level and about log2(n / leaf_size) levels, with no Python loop
over nodes.

Nodes come out in level order (breadth first) and the two children of a node are adjacent.
This is the layout the chunked traversal wants (docs/design.md section 6); stack traversal does
not care. The same topology serves the cluster tree (over surfels), the shadow-ray BVH (over
triangle centroids) and receiver reordering (over positions and normals).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class KdTopology:
    """Topology of a binary kd-tree in level order.

    - `order`: int64 (N,), tree order -> input index: `points[order]` is in tree order.
    - `node_begin`, `node_count`: int64 (K,), the node's range in tree order.
    - `node_first_child`: int64 (K,), index of the left child (the right one follows it),
      -1 for leaves.
    - `node_level`: int32 (K,), depth (root = 0).
    """

    order: np.ndarray
    node_begin: np.ndarray
    node_count: np.ndarray
    node_first_child: np.ndarray
    node_level: np.ndarray

    @property
    def node_total(self) -> int:
        return int(self.node_begin.shape[0])

    @property
    def is_leaf(self) -> np.ndarray:
        return self.node_first_child < 0


def kd_node_total(n: int, leaf_size: int = 8) -> int:
    """The node count `build_kd_topology` gives `n` points (it depends on the count alone:
    every node of more than `leaf_size` points splits into (c + 1) // 2 and c // 2)."""
    if leaf_size < 1:
        raise ValueError(f"leaf_size: expected >= 1, got {leaf_size}")
    level = {int(n): 1}  # point count -> nodes of that count on the level
    total = 1
    while True:
        nxt: dict[int, int] = {}
        for count, many in level.items():
            if count > leaf_size:
                for half in ((count + 1) // 2, count // 2):
                    nxt[half] = nxt.get(half, 0) + many
        if not nxt:
            return total
        total += sum(nxt.values())
        level = nxt


def build_kd_topology(points: np.ndarray, leaf_size: int = 8) -> KdTopology:
    """Median-split kd-tree over `points` (float (N, D)), leaves of at most `leaf_size`."""
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2:
        raise ValueError(f"points: expected shape (N, D), got {pts.shape}")
    if leaf_size < 1:
        raise ValueError(f"leaf_size: expected >= 1, got {leaf_size}")
    n = pts.shape[0]
    order = np.arange(n, dtype=np.int64)
    begins = [np.zeros(1, np.int64)]
    counts = [np.array([n], np.int64)]
    levels_first_child = []
    level = 0
    cur_begin, cur_count = begins[0], counts[0]
    next_index = 1
    while True:
        split = cur_count > leaf_size
        first_child = np.full(cur_count.shape[0], -1, np.int64)
        if not np.any(split):
            levels_first_child.append(first_child)
            break
        sb, sc = cur_begin[split], cur_count[split]
        # Points of the nodes that split: one lexsort by (node, coordinate along longest axis).
        seg = np.repeat(np.arange(sb.shape[0]), sc)
        idx = np.repeat(sb - np.cumsum(np.concatenate([[0], sc[:-1]])), sc) + np.arange(sc.sum())
        p = pts[order[idx]]
        starts = np.concatenate([[0], np.cumsum(sc)[:-1]])
        lo = np.minimum.reduceat(p, starts, axis=0)
        hi = np.maximum.reduceat(p, starts, axis=0)
        axis = np.argmax(hi - lo, axis=1)
        key = p[np.arange(p.shape[0]), axis[seg]]
        perm = _segmented_order(seg, key, lo[np.arange(sb.shape[0]), axis],
                                hi[np.arange(sb.shape[0]), axis])
        order[idx] = order[idx][perm]
        left = (sc + 1) // 2
        child_begin = np.column_stack([sb, sb + left]).reshape(-1)
        child_count = np.column_stack([left, sc - left]).reshape(-1)
        first_child[split] = next_index + 2 * np.arange(sb.shape[0])
        next_index += child_begin.shape[0]
        levels_first_child.append(first_child)
        begins.append(child_begin)
        counts.append(child_count)
        cur_begin, cur_count = child_begin, child_count
        level += 1
    node_level = np.concatenate([np.full(b.shape[0], i, np.int32) for i, b in enumerate(begins)])
    return KdTopology(
        order=order,
        node_begin=np.concatenate(begins),
        node_count=np.concatenate(counts),
        node_first_child=np.concatenate(levels_first_child),
        node_level=node_level,
    )


def _segmented_order(seg: np.ndarray, key: np.ndarray, seg_lo: np.ndarray,
                     seg_hi: np.ndarray) -> np.ndarray:
    """The permutation that sorts points by (segment, key), `seg` ascending, as
    `np.lexsort((key, seg))` does, but 10-20x faster: each key is mapped into its segment's
    [seg, seg + 0.5] (monotone within the segment, from the segment's key range), and one
    stable sort of the nearly sorted result does the rest. Keys closer than about 1e-11 of
    their segment's extent may swap (they are ties for a median split)."""
    extent = seg_hi - seg_lo
    scale = np.where(extent > 0, 0.5 / np.where(extent > 0, extent, 1.0), 0.0)
    composite = seg + (key - seg_lo[seg]) * scale[seg]
    return np.argsort(composite, kind="stable")


def node_bounds(topology: KdTopology, lo_items: np.ndarray, hi_items: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Bounding boxes of every node from per-item boxes given in tree order.

    `lo_items`, `hi_items`: float (N, 3) in tree order. Returns float (K, 3) lo and hi.
    """
    return (_reduce_up(topology, lo_items, np.minimum),
            _reduce_up(topology, hi_items, np.maximum))


def reduce_to_nodes(topology: KdTopology, item_values: np.ndarray) -> np.ndarray:
    """Sum of `item_values` (float (N, ...) in tree order) over each node's range, float64
    (K, ...). Cheaper than a prefix sum over all items, and it is called once per bounce for
    the tree's power."""
    return _reduce_up(topology, item_values, np.add, np.float64)


def _reduce_up(topology: KdTopology, items: np.ndarray, ufunc, dtype=None) -> np.ndarray:
    """`ufunc` reduced over each node's range of `items` (N, ...) in tree order: leaves
    reduce their items (one `reduceat`, in `dtype` if given), parents their two children,
    deepest level first. (K, ...)."""
    items = np.asarray(items)
    out = np.zeros((topology.node_total,) + items.shape[1:], dtype or items.dtype)
    leaf = np.flatnonzero(topology.is_leaf & (topology.node_count > 0))
    if leaf.size:
        starts = topology.node_begin[leaf]
        srt = np.argsort(starts)  # reduceat wants increasing starts; leaves partition the items
        out[leaf[srt]] = ufunc.reduceat(items, starts[srt], axis=0, dtype=dtype)
    for level in range(int(topology.node_level.max(initial=0)), -1, -1):
        inner = np.flatnonzero((topology.node_level == level) & ~topology.is_leaf)
        if inner.size:
            child = topology.node_first_child[inner]
            out[inner] = ufunc(out[child], out[child + 1])
    return out


def node_parents(first_child: np.ndarray) -> np.ndarray:
    """Parent of each node of a binary tree given by its nodes' first children (the right one
    follows it; -1 for leaves), int64 (K,); -1 for the root."""
    first_child = np.asarray(first_child, np.int64)
    parent = np.full(first_child.shape[0], -1, np.int64)
    inner = np.flatnonzero(first_child >= 0)
    parent[first_child[inner]] = inner
    parent[first_child[inner] + 1] = inner
    return parent


def spread_bits(v: np.ndarray) -> np.ndarray:
    """Insert two zero bits between the low 21 bits of each value (3-D Morton)."""
    v = v.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in [(32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)]:
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def morton_code(cells: np.ndarray) -> np.ndarray:
    """3-D Morton code (uint64) of non-negative integer cells (N, 3), 21 bits per axis."""
    c = np.asarray(cells)
    return (spread_bits(c[:, 0]) | (spread_bits(c[:, 1]) << np.uint64(1))
            | (spread_bits(c[:, 2]) << np.uint64(2)))
