"""Chunked node layout for the paper's chunked traversal (section 3.2, docs/design.md section 6).

How it works
------------
The level-order tree is cut into treelets: the top one is the root and the next `depth`
levels; below it, every sibling pair at level 1 + k * depth roots a treelet of `depth` levels.
With `depth` = floor(log2(chunk_size + 2)) - 2 a treelet holds at most chunk_size nodes
(126 for chunk_size 128). Treelets are ordered by band (how deep they start), then by the
level-order index of their root, so a child treelet always comes after its parent; small
treelets near the leaves are packed greedily into chunks of at most `chunk_size` nodes, in that
order. Inside a treelet nodes keep level order, so the two children of a node stay adjacent.

A receiver traversing the tree therefore moves from chunk to chunk in increasing order: one
sweep over the chunks (skipping those none of a work-group's receivers needs) finishes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kdtree import node_parents
from .records import NODE_DTYPE


@dataclass(frozen=True)
class ChunkLayout:
    """Nodes renumbered into chunks.

    - `nodes`: NODE_DTYPE (K,), in chunk order (`first_child` remapped).
    - `node_order`: int64 (K,), chunk order -> level order: `level_nodes[node_order]`.
    - `node_chunk`: int32 (K,), chunk of each node (chunk order), non-decreasing.
    - `chunk_begin`: int32 (C + 1,), first node of each chunk, then K.
    """

    nodes: np.ndarray
    node_order: np.ndarray
    node_chunk: np.ndarray
    chunk_begin: np.ndarray

    @property
    def chunk_count(self) -> int:
        return int(self.chunk_begin.shape[0] - 1)

    @property
    def max_chunk_nodes(self) -> int:
        return int(np.diff(self.chunk_begin).max()) if self.chunk_count else 0


def treelet_depth(chunk_size: int) -> int:
    """Levels per treelet so that a sibling-pair treelet (2 (2^d - 1) nodes) fits."""
    if chunk_size < 6:
        raise ValueError(f"chunk_size: expected >= 6, got {chunk_size}")
    d = 1
    while 2 * (2 ** (d + 1) - 1) <= chunk_size:
        d += 1
    return d


def chunk_layout(nodes: np.ndarray, node_level: np.ndarray, chunk_size: int = 128) -> ChunkLayout:
    """Lay out level-order `nodes` (NODE_DTYPE, children adjacent) in chunks (see above)."""
    k = nodes.shape[0]
    depth = treelet_depth(chunk_size)
    level = np.asarray(node_level, np.int64)
    first_child = nodes["first_child"].astype(np.int64)
    inner = np.flatnonzero(first_child >= 0)
    parent = node_parents(first_child)
    # Band of each node: 0 for levels 0..depth, then bands of `depth` levels.
    band = np.where(level <= depth, 0, (level - 1) // depth)
    # Treelet key: the ancestor at level band * depth (the root for band 0; for deeper bands
    # the parent of the sibling pair that roots the treelet).
    key = np.arange(k)
    key_level = band * depth
    for _ in range(depth + 1):
        up = level[key] > key_level
        if not np.any(up):
            break
        key = np.where(up, parent[key], key)
    order = np.lexsort((np.arange(k), key, band))  # band, then treelet key, then level order
    # Greedy packing of consecutive treelets into chunks.
    key_sorted = key[order]
    starts = np.flatnonzero(np.r_[True, key_sorted[1:] != key_sorted[:-1]])
    sizes = np.diff(np.r_[starts, k])
    chunk_of_treelet = np.empty(len(sizes), np.int64)
    chunk, fill = 0, 0
    for t, size in enumerate(sizes):  # one entry per treelet: K / ~100 iterations
        if fill and fill + size > chunk_size:
            chunk, fill = chunk + 1, 0
        chunk_of_treelet[t] = chunk
        fill += size
    node_chunk = np.repeat(chunk_of_treelet, sizes).astype(np.int32)
    chunk_begin = np.r_[np.searchsorted(node_chunk, np.arange(chunk + 1)), k].astype(np.int32)
    new_index = np.empty(k, np.int64)
    new_index[order] = np.arange(k)
    out = nodes[order].copy()
    fc = out["first_child"]
    out["first_child"] = np.where(fc >= 0, new_index[np.maximum(fc, 0)], -1)
    assert np.all(new_index[first_child[inner] + 1] == new_index[first_child[inner]] + 1)
    return ChunkLayout(nodes=out.astype(NODE_DTYPE), node_order=order, node_chunk=node_chunk,
                       chunk_begin=chunk_begin)


def chunk_waves(layout: ChunkLayout) -> np.ndarray:
    """Wave of each chunk: the longest chain of chunks above it (a node in chunk a with a child
    in chunk b != a makes b at least one wave after a). int64 (C,)."""
    nodes = layout.nodes
    inner = np.flatnonzero(nodes["first_child"] >= 0)
    src = np.r_[inner, inner].astype(np.int64)
    dst = np.r_[nodes["first_child"][inner], nodes["first_child"][inner] + 1].astype(np.int64)
    a, b = layout.node_chunk[src], layout.node_chunk[dst]
    cross = a != b
    a, b = np.unique(np.stack([a[cross], b[cross]], 1), axis=0).T if cross.any() else (a[:0],
                                                                                        b[:0])
    wave = np.zeros(layout.chunk_count, np.int64)
    for _ in range(layout.chunk_count):  # one round per wave: about tree depth / treelet depth
        new = wave.copy()
        np.maximum.at(new, b, wave[a] + 1)
        if np.array_equal(new, wave):
            break
        wave = new
    return wave


def wave_layout(layout: ChunkLayout) -> tuple[ChunkLayout, np.ndarray]:
    """The same chunks reordered by wave (then by their order), and each wave's first chunk
    (int64 (W + 1,), then C). Every chunk a chunk's nodes defer to is in a later wave, so once a
    wave is done the next wave's chunks know every receiver that needs them."""
    wave = chunk_waves(layout)
    corder = np.lexsort((np.arange(layout.chunk_count), wave))
    sizes = np.diff(layout.chunk_begin)
    # Nodes chunk by chunk in the new chunk order; inside a chunk they keep their order.
    order = np.concatenate([np.arange(layout.chunk_begin[c], layout.chunk_begin[c + 1])
                            for c in corder]) if len(corder) else np.zeros(0, np.int64)
    k = layout.nodes.shape[0]
    new_index = np.empty(k, np.int64)
    new_index[order] = np.arange(k)
    out = layout.nodes[order].copy()
    fc = out["first_child"]
    out["first_child"] = np.where(fc >= 0, new_index[np.maximum(fc, 0)], -1)
    chunk_begin = np.r_[0, np.cumsum(sizes[corder])].astype(np.int32)
    node_chunk = np.repeat(np.arange(len(corder)), sizes[corder]).astype(np.int32)
    wave_sorted = wave[corder]
    wave_begin = np.r_[np.searchsorted(wave_sorted, np.arange(wave_sorted.max() + 1)),
                       len(corder)].astype(np.int64)
    return ChunkLayout(nodes=out.astype(NODE_DTYPE), node_order=layout.node_order[order],
                       node_chunk=node_chunk, chunk_begin=chunk_begin), wave_begin
