"""The cluster tree over surfels (`addon.core.cluster_tree`, docs/design.md section 3).

Node summaries (SH of projected area, area vector, power terms, center) are checked against
sums over each node's own surfels computed here directly, node by node; bounds contain every
disk; the tree order is a permutation; `node_power` is linear in radiance.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.cluster_tree import LEAF_SIZE, build_cluster_tree
from addon.core.records import NODE_DTYPE, POWER_TERMS, SURFEL_DTYPE
from addon.core.sh import clamped_cosine_sh
from addon.core.surfels import Surfels


def random_surfels(n: int, seed: int, *, spread: float = 3.0) -> Surfels:
    """n surfels with random positions, unit normals, areas, albedo and emission."""
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    f32 = np.float32
    return Surfels(
        position=rng.uniform(-spread, spread, (n, 3)).astype(f32),
        normal=normal.astype(f32),
        area=rng.uniform(1e-3, 0.05, n).astype(f32),
        albedo=rng.uniform(0, 1, (n, 3)).astype(f32),
        emission=rng.uniform(0, 2, (n, 3)).astype(f32),
        triangle=np.arange(n, dtype=np.int32),
    )


def node_surfels(tree, node: int) -> np.ndarray:
    """Indices (surfel order) of the surfels under `node`."""
    nd = tree.nodes[node]
    return tree.surfel_order[nd["surfel_begin"]:nd["surfel_begin"] + nd["surfel_count"]]


SIZES = [1, 2, 8, 9, 100, 2000]


@pytest.mark.parametrize("n", SIZES)
def test_structure(n):
    """surfel_order is a permutation, tree-order surfel records are the permuted surfels,
    leaves hold <= LEAF_SIZE and partition the surfels, children follow their parent."""
    s = random_surfels(n, n)
    tree = build_cluster_tree(s)
    nodes = tree.nodes
    assert nodes.dtype == NODE_DTYPE and tree.surfels.dtype == SURFEL_DTYPE
    assert np.array_equal(np.sort(tree.surfel_order), np.arange(n))
    o = tree.surfel_order
    np.testing.assert_array_equal(tree.surfels["position"], s.position[o])
    np.testing.assert_array_equal(tree.surfels["normal"], s.normal[o])
    np.testing.assert_array_equal(tree.surfels["area"], s.area[o])
    np.testing.assert_allclose(tree.surfels["radius"], np.sqrt(s.area[o] / np.pi), rtol=1e-6)
    leaf = nodes["first_child"] < 0
    assert np.all(nodes["surfel_count"][leaf] <= LEAF_SIZE)
    assert np.all(nodes["surfel_count"][leaf] >= 1)
    seen = np.zeros(n, int)
    for b, c in zip(nodes["surfel_begin"][leaf], nodes["surfel_count"][leaf]):
        seen[b:b + c] += 1
    assert np.all(seen == 1)
    inner = np.flatnonzero(~leaf)
    fc = nodes["first_child"][inner]
    assert np.all(fc > inner)
    assert np.all(nodes["surfel_count"][fc] + nodes["surfel_count"][fc + 1]
                  == nodes["surfel_count"][inner])
    assert nodes["surfel_begin"][0] == 0 and nodes["surfel_count"][0] == n
    assert tree.node_count == len(nodes) and tree.depth == int(tree.topology.node_level.max()) + 1
    np.testing.assert_array_equal(tree.surfel_sh,
                                  clamped_cosine_sh(s.normal[o], s.area[o]).astype(np.float32))


@pytest.mark.parametrize("n", SIZES)
def test_node_summaries_equal_direct_sums(n):
    """sh_area, area_vector and the area-weighted center of every node equal the sums over
    that node's surfels, computed directly from the Surfels (float32 rounding only)."""
    s = random_surfels(n, 100 + n)
    tree = build_cluster_tree(s)
    sh = clamped_cosine_sh(s.normal.astype(np.float64), s.area.astype(np.float64))
    vec = s.normal.astype(np.float64) * s.area[:, None]
    total_area = s.area.sum(dtype=np.float64)
    for k, nd in enumerate(tree.nodes):
        idx = node_surfels(tree, k)
        area = s.area[idx].astype(np.float64)
        np.testing.assert_allclose(nd["sh_area"], sh[idx].sum(axis=0), rtol=1e-5,
                                   atol=1e-6 * total_area)
        np.testing.assert_allclose(nd["area_vector"], vec[idx].sum(axis=0), rtol=1e-5,
                                   atol=1e-6 * total_area)
        center = (s.position[idx] * area[:, None]).sum(axis=0) / area.sum()
        np.testing.assert_allclose(nd["center"], center, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("n", SIZES)
def test_bounds_contain_every_disk(n):
    """Each node's box contains center +- radius of every surfel under it (exactly for the
    centers, to float32 rounding for the disk extents) and is no larger than needed."""
    s = random_surfels(n, 200 + n)
    tree = build_cluster_tree(s)
    radius = np.sqrt(s.area.astype(np.float64) / np.pi)
    tol = 1e-6 * 3.0
    for k, nd in enumerate(tree.nodes):
        idx = node_surfels(tree, k)
        p = s.position[idx].astype(np.float64)
        lo, hi = nd["lo"].astype(np.float64), nd["hi"].astype(np.float64)
        assert np.all(lo <= p) and np.all(p <= hi)
        assert np.all(lo <= p - radius[idx, None] + tol)
        assert np.all(p + radius[idx, None] - tol <= hi)
        np.testing.assert_allclose(lo, (p - radius[idx, None]).min(axis=0), atol=tol)
        np.testing.assert_allclose(hi, (p + radius[idx, None]).max(axis=0), atol=tol)


@pytest.mark.parametrize("n", SIZES)
def test_node_power_equals_direct_sums(n):
    """node_power(B)[k] = sum over node k's surfels of B_i (SH_i, A_i n_i), per channel."""
    s = random_surfels(n, 300 + n)
    tree = build_cluster_tree(s)
    rad = np.random.default_rng(n).uniform(0, 3, (n, 3))
    power = tree.node_power(rad)
    assert power.shape == (tree.node_count, 3, POWER_TERMS) and power.dtype == np.float32
    terms = np.concatenate([clamped_cosine_sh(s.normal.astype(np.float64),
                                              s.area.astype(np.float64)),
                            s.normal.astype(np.float64) * s.area[:, None]], axis=1)
    scale = (rad.max() * s.area.sum(dtype=np.float64))
    for k in range(tree.node_count):
        idx = node_surfels(tree, k)
        want = (rad[idx, :, None] * terms[idx, None, :]).sum(axis=0)
        np.testing.assert_allclose(power[k], want, rtol=1e-5, atol=1e-6 * scale)


def test_node_power_is_linear_and_matches_area_at_unit_radiance():
    """node_power(a B1 + b B2) = a node_power(B1) + b node_power(B2); with B = 1 the power
    terms equal the geometry (sh_area, area_vector) in every channel."""
    n = 500
    s = random_surfels(n, 7)
    tree = build_cluster_tree(s)
    rng = np.random.default_rng(8)
    b1, b2 = rng.uniform(0, 1, (n, 3)), rng.uniform(0, 5, (n, 3))
    p1, p2 = tree.node_power(b1).astype(np.float64), tree.node_power(b2).astype(np.float64)
    scale = 5 * s.area.sum(dtype=np.float64)
    got = tree.node_power(2.5 * b1 + 0.5 * b2)
    np.testing.assert_allclose(got, 2.5 * p1 + 0.5 * p2, rtol=1e-5, atol=1e-6 * scale)
    np.testing.assert_allclose(tree.node_power(np.zeros((n, 3))), 0.0)
    ones = tree.node_power(np.ones((n, 3)))
    for c in range(3):
        np.testing.assert_allclose(ones[:, c, :9], tree.nodes["sh_area"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(ones[:, c, 9:], tree.nodes["area_vector"], rtol=1e-5,
                                   atol=1e-6)


def test_root_sums_equal_totals():
    """The root holds every surfel: its area SH, area vector, power and center are totals."""
    n = 3000
    s = random_surfels(n, 9)
    tree = build_cluster_tree(s)
    root = tree.nodes[0]
    a = s.area.astype(np.float64)
    nrm = s.normal.astype(np.float64)
    np.testing.assert_allclose(root["sh_area"], clamped_cosine_sh(nrm, a).sum(axis=0),
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(root["area_vector"], (nrm * a[:, None]).sum(axis=0), atol=1e-5)
    # Band 0 of the clamped cosine is A pi Y00: the root's sh_area[0] is pi Y00 total area.
    assert root["sh_area"][0] == pytest.approx(np.pi * 0.28209479177387814 * a.sum(), rel=1e-5)
    np.testing.assert_allclose(root["center"], (s.position * a[:, None]).sum(0) / a.sum(),
                               atol=1e-5)
    np.testing.assert_allclose(root["lo"], (s.position - np.sqrt(a / np.pi)[:, None]).min(0),
                               atol=1e-6)
    rad = np.random.default_rng(1).uniform(0, 1, (n, 3))
    p = tree.node_power(rad)[0]
    np.testing.assert_allclose(p[:, 9:], (rad[:, :, None] * (nrm * a[:, None])[:, None, :])
                               .sum(axis=0), rtol=1e-5, atol=1e-5)


def test_coincident_and_flat_surfels():
    """All surfels at one point, or all in one plane with one normal: the build still gives
    valid leaves and exact sums (no division by a zero extent)."""
    n = 100
    base = random_surfels(n, 11)
    same_point = Surfels(np.zeros((n, 3), np.float32), base.normal, base.area, base.albedo,
                         base.emission, base.triangle)
    flat_pos = base.position.copy()
    flat_pos[:, 2] = 0
    flat = Surfels(flat_pos, np.tile(np.float32([0, 0, 1]), (n, 1)), base.area, base.albedo,
                   base.emission, base.triangle)
    for s in (same_point, flat):
        tree = build_cluster_tree(s)
        assert np.all(tree.nodes["surfel_count"][tree.nodes["first_child"] < 0] <= LEAF_SIZE)
        for field in NODE_DTYPE.names:
            assert np.all(np.isfinite(tree.nodes[field]))
        assert tree.nodes["sh_area"][0, 0] == pytest.approx(
            np.pi * 0.28209479177387814 * s.area.sum(dtype=np.float64), rel=1e-5)


def test_empty_surfels_raise_a_clear_error():
    """No surfels (a scene without area): ValueError that says there are no surfels."""
    z3 = np.zeros((0, 3), np.float32)
    empty = Surfels(z3, z3, np.zeros(0, np.float32), z3, z3, np.zeros(0, np.int32))
    with pytest.raises(ValueError, match="no surfels"):
        build_cluster_tree(empty)
