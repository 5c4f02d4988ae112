"""Topology invariants of the level-order kd-tree (`addon.core.kdtree`) on many point sets.

Every node owns a contiguous range of `order`; leaves partition [0, N); the two children of a
node are adjacent, come after it and split its range in two; the split is a median split along
the longest axis of the node's points. `node_bounds` and `reduce_to_nodes` are checked against
sums and boxes computed node by node.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.kdtree import build_kd_topology, kd_node_total, node_bounds, reduce_to_nodes


def _point_sets():
    rng = np.random.default_rng(1234)
    clustered = np.concatenate([rng.normal(c, 1e-3, (100, 3)) for c in rng.uniform(-5, 5, (5, 3))])
    dup = np.repeat(rng.uniform(-1, 1, (10, 3)), 20, axis=0)
    return {
        "n1": rng.uniform(-1, 1, (1, 3)),
        "n7": rng.uniform(-1, 1, (7, 3)),
        "n8": rng.uniform(-1, 1, (8, 3)),
        "n9": rng.uniform(-1, 1, (9, 3)),
        "n1000": rng.uniform(-1, 1, (1000, 3)),
        "flat": np.column_stack([rng.uniform(-1, 1, (300, 2)), np.zeros(300)]),
        "clustered": clustered,
        "duplicates": dup,
        "all_equal": np.ones((57, 3)),
        "6d": rng.normal(size=(777, 6)),
    }


POINT_SETS = _point_sets()
CASES = [(name, leaf) for name in POINT_SETS for leaf in (8, 1, 3)]


def _check_topology(pts: np.ndarray, leaf_size: int) -> None:
    n = pts.shape[0]
    t = build_kd_topology(pts, leaf_size)
    k = t.node_total
    assert t.order.dtype == np.int64 and t.order.shape == (n,)
    assert np.array_equal(np.sort(t.order), np.arange(n)), "order is not a permutation"
    assert t.node_begin.shape == t.node_count.shape == t.node_first_child.shape == (k,)
    assert t.node_begin[0] == 0 and t.node_count[0] == n and t.node_level[0] == 0

    # Leaves partition [0, N) and hold at most leaf_size items.
    leaf = t.is_leaf
    assert np.all(t.node_count[leaf] <= leaf_size)
    covered = np.zeros(n, np.int64)
    for b, c in zip(t.node_begin[leaf], t.node_count[leaf]):
        covered[b:b + c] += 1
    assert np.all(covered == 1), "leaves do not partition the items"

    # Children adjacent, after their parent, one level deeper, together exactly its range.
    inner = np.flatnonzero(~leaf)
    assert np.all(t.node_count[inner] > leaf_size), "a node that fits a leaf was split"
    c = t.node_first_child[inner]
    assert np.all(c > inner) and np.all(c + 1 < k)
    assert np.all(t.node_level[c] == t.node_level[inner] + 1)
    assert np.all(t.node_level[c + 1] == t.node_level[inner] + 1)
    assert np.all(t.node_begin[c] == t.node_begin[inner])
    assert np.all(t.node_begin[c + 1] == t.node_begin[c] + t.node_count[c])
    assert np.all(t.node_count[c] + t.node_count[c + 1] == t.node_count[inner])
    assert np.all((t.node_count[c] - t.node_count[c + 1] >= 0)
                  & (t.node_count[c] - t.node_count[c + 1] <= 1)), "not split by count"
    # Every node except the root is the child of exactly one node; levels never decrease.
    parents = np.zeros(k, np.int64)
    np.add.at(parents, np.concatenate([c, c + 1]), 1)
    assert parents[0] == 0 and np.all(parents[1:] == 1)
    assert np.all(np.diff(t.node_level) >= 0), "nodes are not in level order"

    # Median split: along the longest axis of the node's points, left <= right.
    p = pts[t.order]
    for node in inner:
        b, cnt = t.node_begin[node], t.node_count[node]
        mine = p[b:b + cnt]
        axis = int(np.argmax(mine.max(axis=0) - mine.min(axis=0)))
        nl = t.node_count[t.node_first_child[node]]
        assert mine[:nl, axis].max() <= mine[nl:, axis].min(), f"node {node} not median-split"

    # node_bounds: every item inside its node's box, and the box is tight.
    d = pts.shape[1]
    lo, hi = node_bounds(t, p, p)
    assert lo.shape == hi.shape == (k, d)
    for node in range(k):
        b, cnt = t.node_begin[node], t.node_count[node]
        mine = p[b:b + cnt]
        np.testing.assert_array_equal(lo[node], mine.min(axis=0))
        np.testing.assert_array_equal(hi[node], mine.max(axis=0))

    # reduce_to_nodes: ones give counts; arbitrary values give per-node sums.
    np.testing.assert_array_equal(reduce_to_nodes(t, np.ones(n)), t.node_count)
    vals = np.arange(n * 2, dtype=np.float64).reshape(n, 2) ** 1.5
    got = reduce_to_nodes(t, vals)
    want = np.array([vals[b:b + cnt].sum(axis=0) for b, cnt in zip(t.node_begin, t.node_count)])
    np.testing.assert_allclose(got, want, rtol=1e-12)


@pytest.mark.parametrize(("name", "leaf_size"), CASES, ids=[f"{a}-leaf{b}" for a, b in CASES])
def test_topology_invariants(name, leaf_size):
    """Permutation, partition by leaves, adjacent children, level order, median split, bounds and
    per-node sums hold for uniform, flat, clustered, duplicated, all-equal and 6-D points."""
    _check_topology(POINT_SETS[name], leaf_size)


def test_empty_point_set_is_one_empty_leaf():
    """N = 0 gives a root leaf with no items; per-node sums are 0."""
    t = build_kd_topology(np.zeros((0, 3)))
    assert t.node_total == 1 and t.order.shape == (0,)
    assert t.node_count[0] == 0 and t.node_first_child[0] == -1
    np.testing.assert_array_equal(reduce_to_nodes(t, np.zeros(0)), [0.0])


def test_small_sets_are_a_single_leaf():
    """Up to leaf_size points the root is a leaf; one more splits it into ceil/floor halves."""
    rng = np.random.default_rng(0)
    for n in range(1, 9):
        t = build_kd_topology(rng.uniform(size=(n, 3)), 8)
        assert t.node_total == 1 and t.is_leaf[0]
    t = build_kd_topology(rng.uniform(size=(9, 3)), 8)
    assert t.node_total == 3
    assert list(t.node_count) == [9, 5, 4] and list(t.node_first_child) == [1, -1, -1]


def test_depth_is_logarithmic():
    """Balanced by count: depth = ceil(log2(N / leaf_size)) levels below the root."""
    rng = np.random.default_rng(3)
    for n in (100, 1000, 4096, 5000):
        t = build_kd_topology(rng.uniform(size=(n, 3)), 8)
        assert int(t.node_level.max()) == int(np.ceil(np.log2(n / 8)))


def test_rejects_bad_arguments():
    """points must be 2-D and leaf_size >= 1; the messages name the argument."""
    with pytest.raises(ValueError, match="points"):
        build_kd_topology(np.zeros(5))
    with pytest.raises(ValueError, match="leaf_size"):
        build_kd_topology(np.zeros((5, 3)), 0)


@pytest.mark.parametrize("leaf_size", [1, 3, 8])
def test_node_total_from_the_count_alone(leaf_size):
    """kd_node_total(n) is the node count of the tree over any n points (the light bake's
    device fit check uses it before the tree is built)."""
    rng = np.random.default_rng(leaf_size)
    for n in [1, 2, 7, 8, 9, 100, 1023, 4097]:
        points = rng.uniform(size=(n, 3))
        assert kd_node_total(n, leaf_size) == build_kd_topology(points, leaf_size).node_total
