"""Clusters an occluder separates (occluded_clusters.py): which nodes are flagged, the segment
kernel they are found with, and what the gather does with a flagged node."""

from __future__ import annotations

import numpy as np

import addon.core.occluded_clusters as occluded
from addon.core.cluster_tree import build_cluster_tree
from addon.core.direct import segment_blocked
from addon.core.gather import Gatherer
from addon.core.gather_reference import gather_reference
from addon.core.ray_reference import any_hit, triangle_edges
from addon.core.records import NODE_CLUTTERED, NODE_SEPARATED
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels, target_surfel_radius
from geometry import make_scene, outward_box, quad

AT, WALL = 0.37, 0.06  # a wall standing on the floor at x = AT, 12 cm thick


def _floor_and_wall():
    """The cluster tree of an 8 x 2 m floor (its surfels alone: the floor's clusters along the
    wall's foot then hold both sides, as a slab's do under the walls standing on it) and the
    scene with a wall across the floor's whole width (the rays' occluder)."""
    floor = quad((0, 0, 0), (4, 0, 0), (0, 1, 0), 16)
    wall = outward_box((AT - WALL, -1.0, 0.0), (AT + WALL, 1.0, 2.0), 4)
    settings = BakeSettings(surfel_budget=6000)
    floor_scene = make_scene([(floor, (0.5, 0.5, 0.5), (0, 0, 0))])
    surfels = make_surfels(floor_scene, settings)
    keep = np.abs(surfels.position[:, 0] - AT) > WALL  # the floor under the wall is buried
    surfels = surfels.subset(keep)
    scene = make_scene([(floor, (0.5, 0.5, 0.5), (0, 0, 0)), (wall, (0.5, 0.5, 0.5), (0, 0, 0))])
    return scene, floor_scene, build_cluster_tree(surfels), target_surfel_radius(scene, settings)


def _sides(tree, node_index):
    """Whether the node's surfels reach left of the wall, right of it."""
    nd = tree.nodes[node_index]
    x = tree.surfels["position"][nd["surfel_begin"]:nd["surfel_begin"] + nd["surfel_count"], 0]
    return bool(np.any(x < AT - WALL)), bool(np.any(x > AT + WALL))


def _random_light_and_receivers(tree, rng):
    """Random surfel radiance float32 (S, 3), and 6 receivers over the floor facing it
    (positions, unit normals: float64 (6, 3))."""
    radiance = rng.uniform(0, 1, (tree.surfels.shape[0], 3)).astype(np.float32)
    pos = np.column_stack([rng.uniform(-3.5, 3.5, 6), rng.uniform(-0.8, 0.8, 6),
                           rng.uniform(0.05, 0.6, 6)])
    nrm = np.column_stack([rng.uniform(-0.5, 0.5, (6, 2)), -np.ones(6)])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return radiance, pos, nrm


def test_segment_blocked_matches_numpy(runtime):
    """The kernel's answer is the brute-force one on random segments through a triangle soup."""
    rng = np.random.default_rng(5)
    tris = rng.uniform(-1, 1, (60, 3, 3))
    scene = make_scene([(tris, (0.5, 0.5, 0.5), (0, 0, 0))])
    start, end = rng.uniform(-1.2, 1.2, (400, 3)), rng.uniform(-1.2, 1.2, (400, 3))
    got = segment_blocked(runtime, scene, start, end)
    want = any_hit(start, end - start, np.ones(400), triangle_edges(scene))
    assert 50 < want.sum() < 350  # both answers occur
    assert np.array_equal(got, want)


def test_only_nodes_across_the_wall_are_separated(runtime, monkeypatch):
    """With the wall, the flagged nodes are exactly those holding floor on both of its sides
    (every one of them: the parents of a separated node are separated); without it, none.
    MIN_RADII keeps the small ones splattable."""
    scene, floor_scene, tree, radius = _floor_and_wall()
    across = np.array([_sides(tree, k) == (True, True) for k in range(tree.node_count)])
    inner = tree.nodes["first_child"] >= 0
    monkeypatch.setattr(occluded, "MIN_RADII", 0.0)
    flagged = occluded.separated_nodes(runtime, scene, tree, radius, None)
    assert flagged.sum() >= 10
    assert not np.any(flagged & ~across)
    print(f"flagged {flagged.sum()} of {np.sum(across & inner)} inner nodes across the wall")
    assert flagged.sum() >= 0.8 * np.sum(across & inner)
    monkeypatch.setattr(occluded, "MIN_RADII", 16.0)
    big = occluded.separated_nodes(runtime, scene, tree, radius, None)
    assert 0 < big.sum() < flagged.sum() and not np.any(big & ~flagged)
    half_diagonal = np.linalg.norm(0.5 * (tree.nodes["hi"] - tree.nodes["lo"]), axis=1)
    assert np.all(half_diagonal[big] >= 16.0 * radius)
    assert not occluded.separated_nodes(runtime, floor_scene, tree, radius, None).any()


def test_a_separated_node_is_opened_never_splatted(runtime):
    """Every node flagged: no cluster is splatted (the counters), every surfel is drawn; some
    flagged: kernel == numpy twin, and the light differs from no flags."""
    _scene, _floor, tree, _radius = _floor_and_wall()
    rng = np.random.default_rng(2)
    radiance, pos, nrm = _random_light_and_receivers(tree, rng)
    counting = Gatherer(runtime, tree, counters=True)
    plain = counting.gather(pos, nrm, radiance)
    assert counting.last_counters[:, 1].min() > 0  # cluster splats
    tree.nodes["flags"] |= NODE_SEPARATED
    counting = Gatherer(runtime, tree, counters=True)
    counting.gather(pos, nrm, radiance)
    assert counting.last_counters[:, 1].max() == 0
    tree.nodes["flags"] = 0
    some = rng.random(tree.node_count) < 0.3
    tree.nodes["flags"][some] |= NODE_SEPARATED
    got = Gatherer(runtime, tree).gather(pos, nrm, radiance)
    want = gather_reference(tree, pos[:3], nrm[:3], radiance)
    np.testing.assert_allclose(got[:3], want, rtol=2e-3, atol=2e-4 * max(1.0, want.max()))
    assert np.abs(got - plain).max() > 1e-5 * plain.max()


def test_nodes_beside_a_box_on_the_floor_are_cluttered(runtime):
    """A 20 cm box standing on a 4 x 4 m floor: the flat nodes it stands on or beside (within
    their own size) are cluttered, and every node above them; the nodes far from it are not,
    and on the bare floor none is."""
    floor = quad((0, 0, 0), (2, 0, 0), (0, 2, 0), 16)
    box = outward_box((0.9, 0.9, 0.0), (1.1, 1.1, 0.2), 2)
    settings = BakeSettings(surfel_budget=6000)
    floor_scene = make_scene([(floor, (0.5,) * 3, (0, 0, 0))])
    surfels = make_surfels(floor_scene, settings)
    tree = build_cluster_tree(surfels)
    scene = make_scene([(floor, (0.5,) * 3, (0, 0, 0)), (box, (0.5,) * 3, (0, 0, 0))])
    radius = target_surfel_radius(scene, settings)
    flagged = occluded.cluttered_nodes(runtime, scene, tree, radius, None)
    assert not occluded.cluttered_nodes(runtime, floor_scene, tree, radius, None).any()
    lo, hi = tree.nodes["lo"].astype(np.float64), tree.nodes["hi"].astype(np.float64)
    center, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    # Reach of the traced lines: twice the half extent from the center, in x and y.
    gap = np.maximum(np.abs(center[:, :2] - 1.0) - 0.1 - occluded.CLUTTER_REACH * half[:, :2],
                     0.0)
    far = np.any(gap > radius, axis=1)
    assert flagged.sum() >= 8 and flagged[0]
    assert not np.any(flagged & far)
    parent = occluded.node_parents(tree.nodes["first_child"].astype(np.int64))
    assert np.all(flagged[parent[np.flatnonzero(flagged)[1:]]])  # ancestors too
    flags = occluded.occluder_flags(runtime, scene, tree, radius, None)
    assert np.array_equal(flags & NODE_CLUTTERED > 0, flagged)


def test_a_cluttered_node_is_splatted_only_when_smaller(runtime):
    """Every node cluttered: more nodes visited than with none, and the light changes; some
    cluttered: kernel == numpy twin."""
    _scene, _floor, tree, _radius = _floor_and_wall()
    rng = np.random.default_rng(4)
    radiance, pos, nrm = _random_light_and_receivers(tree, rng)
    counting = Gatherer(runtime, tree, counters=True)
    plain_light = counting.gather(pos, nrm, radiance)
    plain = counting.last_counters.copy()
    tree.nodes["flags"] |= NODE_CLUTTERED
    counting = Gatherer(runtime, tree, counters=True)
    light = counting.gather(pos, nrm, radiance)
    assert counting.last_counters[:, 0].sum() > 1.2 * plain[:, 0].sum()  # nodes visited
    assert np.abs(light - plain_light).max() > 1e-5 * plain_light.max()
    tree.nodes["flags"] = 0
    tree.nodes["flags"][rng.random(tree.node_count) < 0.5] |= NODE_CLUTTERED
    got = Gatherer(runtime, tree).gather(pos, nrm, radiance)
    want = gather_reference(tree, pos[:3], nrm[:3], radiance)
    np.testing.assert_allclose(got[:3], want, rtol=2e-3, atol=2e-4 * max(1.0, want.max()))
