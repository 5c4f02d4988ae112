"""Every traversal variant and receiver order gives the stack traversal's result (float
rounding), the chunk layout keeps the tree intact, and the counters add up."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.chunks import chunk_layout, chunk_waves, treelet_depth, wave_layout
from addon.core.cluster_tree import build_cluster_tree
from addon.core.gather import Gatherer
from addon.core.records import COUNTER_NAMES
from addon.core.reorder import receiver_order
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels
from geometry import inward_box, make_scene, quad


@pytest.fixture(scope="module")
def room():
    rng = np.random.default_rng(3)
    parts = [(inward_box(1.0, 4), (0.6, 0.5, 0.4), (0, 0, 0)),
             (quad((0.2, -0.1, -0.5), (0.3, 0, 0), (0, 0.3, 0.1), 3), (0.9,) * 3, (2, 1, 1))]
    scene = make_scene(parts)
    surfels = make_surfels(scene, BakeSettings(surfel_budget=6000))
    tree = build_cluster_tree(surfels)
    radiance = rng.uniform(0, 1, (surfels.count, 3)).astype(np.float32)
    pick = rng.choice(surfels.count, 300, replace=False)
    return tree, radiance, surfels.position[pick], surfels.normal[pick]


@pytest.mark.parametrize("chunk_size", [16, 128])
def test_chunk_layout_is_the_same_tree(room, chunk_size):
    tree = room[0]
    layout = chunk_layout(tree.nodes, tree.topology.node_level, chunk_size)
    assert np.all(np.diff(layout.chunk_begin) > 0)
    assert layout.max_chunk_nodes <= chunk_size
    assert np.all(np.diff(layout.node_chunk) >= 0)
    nodes = layout.nodes
    inner = np.flatnonzero(nodes["first_child"] >= 0)
    fc = nodes["first_child"][inner]
    # Children come in no earlier chunk than their parent, and map to the original children.
    assert np.all(layout.node_chunk[fc] >= layout.node_chunk[inner])
    orig = tree.nodes
    old = layout.node_order
    np.testing.assert_array_equal(old[fc], orig["first_child"][old[inner]])
    np.testing.assert_array_equal(old[fc + 1], orig["first_child"][old[inner]] + 1)
    np.testing.assert_array_equal(nodes["surfel_begin"], orig["surfel_begin"][old])
    d = treelet_depth(chunk_size)  # the deepest treelet whose sibling-pair form still fits
    assert 2 * (2**d - 1) <= chunk_size < 2 * (2 ** (d + 1) - 1)
    assert 2 ** (d + 1) - 1 <= chunk_size  # the top treelet (root + d levels) fits too


def test_wave_layout_is_the_same_tree_in_waves(room):
    """Chunks sorted by wave: the same tree, and every chunk a node defers to is in a later
    wave (so one pass over the waves, in chunk order, finishes every receiver)."""
    tree = room[0]
    base = chunk_layout(tree.nodes, tree.topology.node_level, 32)
    layout, wave_begin = wave_layout(base)
    assert wave_begin[0] == 0 and wave_begin[-1] == layout.chunk_count == base.chunk_count
    assert np.all(np.diff(wave_begin) > 0) and np.all(np.diff(layout.node_chunk) >= 0)
    wave = np.searchsorted(wave_begin, np.arange(layout.chunk_count), side="right") - 1
    np.testing.assert_array_equal(wave, chunk_waves(layout))
    nodes, orig = layout.nodes, tree.nodes
    inner = np.flatnonzero(nodes["first_child"] >= 0)
    for k in (0, 1):
        child = nodes["first_child"][inner] + k
        a, b = layout.node_chunk[inner], layout.node_chunk[child]
        assert np.all((a == b) | (wave[b] > wave[a]))
        assert np.all(child > inner)
        np.testing.assert_array_equal(layout.node_order[child],
                                      orig["first_child"][layout.node_order[inner]] + k)
    np.testing.assert_array_equal(nodes["surfel_begin"], orig["surfel_begin"][layout.node_order])


@pytest.mark.parametrize("reorder", ["kdtree", "morton"])
def test_reordering_changes_nothing(runtime, room, reorder):
    """Dispatch order only changes which work-item does what: results equal (float rounding)."""
    tree, radiance, pos, nrm = room
    base = Gatherer(runtime, tree, reorder="none").gather(pos, nrm, radiance)
    got = Gatherer(runtime, tree, reorder=reorder, local_size=16).gather(pos, nrm, radiance)
    np.testing.assert_allclose(got, base, rtol=1e-5, atol=1e-7)


CHUNKED = [("chunked_local", dict(chunk_order="depth_first")),
           ("chunked_local", dict(chunk_order="sweep")),
           # Batches of 128 of the 300 receivers: three batches, the last one partial.
           ("chunked_constant", dict(batch_size=128))]


@pytest.mark.parametrize("traversal,options", CHUNKED, ids=[
    "local-depth_first", "local-sweep", "constant"])
@pytest.mark.parametrize("chunk_size", [32, 128])
def test_chunked_traversal_visits_what_the_stack_visits(runtime, monkeypatch, room, chunk_size,
                                                        traversal, options):
    """The chunked traversals reach exactly the stack's nodes and draw exactly its splats
    (counters equal, completeness equal); only the order of the fragments differs, which moves
    the depth-layer compositing of a pixel a little (raster.h), so radiance agrees closely but
    not bit for bit. Without OPEN_BEHIND (gather_rules.py), whose decision to open a node reads
    the cube as drawn so far, so that another order opens other nodes."""
    import addon.core.gather as gather_module

    defines = gather_module.kernel_defines
    monkeypatch.setattr(gather_module, "kernel_defines",
                        lambda: {**defines(), "OPEN_BEHIND": "0"})
    tree, radiance, pos, nrm = room
    kw = dict(chunk_size=chunk_size, pending_size=512, local_size=16, **options)
    stack = Gatherer(runtime, tree, traversal="stack", reorder="none", counters=True)
    chunked = Gatherer(runtime, tree, traversal=traversal, reorder="none", counters=True, **kw)
    base = stack.gather(pos, nrm, radiance)
    got = chunked.gather(pos, nrm, radiance)
    np.testing.assert_array_equal(chunked.last_counters[:, :4], stack.last_counters[:, :4])
    assert np.abs(got - base).max() < 0.03 * base.max()
    assert np.abs(got - base).mean() < 0.005 * base.mean()
    area = [Gatherer(runtime, tree, traversal=t, completeness_test=True,
                     **(kw if t != "stack" else {})).gather(pos, nrm, radiance)[:, 0]
            for t in ("stack", traversal)]
    np.testing.assert_allclose(area[1], area[0], rtol=1e-4)  # float32 sums in another order


def test_constant_chunks_match_the_numpy_twin(runtime):
    """The __constant variant against gather_reference (the stack's order) in a small room,
    within the order-dependence tolerance above. (Random soups of crossing triangles make the
    compositing far more order-dependent: chunked_local differs from the twin by up to 8%
    there.)"""
    from addon.core.gather_reference import gather_reference

    rng = np.random.default_rng(3)
    parts = [(inward_box(1.0, 4), (0.6, 0.5, 0.4), (0, 0, 0)),
             (quad((0.2, -0.1, -0.5), (0.3, 0, 0), (0, 0.3, 0.1), 3), (0.9,) * 3, (2, 1, 1))]
    surfels = make_surfels(make_scene(parts), BakeSettings(surfel_budget=1500))
    tree = build_cluster_tree(surfels)
    radiance = rng.uniform(0, 1, (surfels.count, 3)).astype(np.float32)
    pick = rng.choice(surfels.count, 8, replace=False)
    pos, nrm = surfels.position[pick], surfels.normal[pick]
    got = Gatherer(runtime, tree, traversal="chunked_constant", chunk_size=16).gather(
        pos, nrm, radiance)
    want = gather_reference(tree, pos, nrm, radiance)
    assert np.abs(got - want).max() < 0.03 * want.max()
    assert np.abs(got - want).mean() < 0.005 * want.mean()


def test_constant_counters_and_launches(runtime, room):
    """Group unions bound what the group's receivers visited; every receiver works in at least
    the root chunk; chunks nobody needs are not launched."""
    tree, radiance, pos, nrm = room
    g = Gatherer(runtime, tree, counters=True, traversal="chunked_constant", chunk_size=32,
                 local_size=16)
    g.gather(pos, nrm, radiance)
    visited, _, _, _, chunks, union_bits = g.last_counters.T
    order = receiver_order(pos, nrm, g.reorder)
    groups = np.arange(len(pos)) // g.local_size
    for k in np.unique(groups):
        members = order[groups == k]
        assert visited[members].max() <= union_bits[members[0]] <= visited[members].sum()
    assert np.all((chunks >= 1) & (chunks <= g.layout.chunk_count))
    assert chunks.max() <= g.last_launches <= g.layout.chunk_count
    assert 0 < g.last_draw_chunks <= chunks.sum()
    # One receiver behind a wall of the room needs few chunks: most launches are skipped.
    g.gather(pos[:1], nrm[:1], radiance)
    assert g.last_launches == g.last_counters[0, 4] < g.layout.chunk_count


def test_counters(runtime, room):
    tree, radiance, pos, nrm = room
    g = Gatherer(runtime, tree, counters=True, traversal="chunked_local", chunk_size=32,
                 pending_size=512, chunk_order="sweep")  # sweep: each chunk loaded at most once
    g.gather(pos, nrm, radiance)
    c = g.last_counters
    assert c.shape == (len(pos), len(COUNTER_NAMES))
    visited, far, mid, near, chunks, union_bits = c.T
    # Below 65536 nodes the union map is exact: a group's union is at least what any of its
    # receivers visited and at most all of them together (receivers are in dispatch order).
    order = receiver_order(pos, nrm, g.reorder)
    groups = np.arange(len(pos)) // g.local_size
    for k in np.unique(groups):
        members = order[groups == k]
        assert visited[members].max() <= union_bits[members[0]] <= visited[members].sum()
        assert np.all(union_bits[members] == union_bits[members[0]])
    assert np.all(visited >= 1) and np.all(visited <= tree.node_count)
    assert np.all(far + mid + near > 0)
    layout = chunk_layout(tree.nodes, tree.topology.node_level, 32)
    assert np.all((chunks >= 1) & (chunks <= layout.chunk_count))


def test_receiver_orders_are_permutations(room):
    _, _, pos, nrm = room
    for method in ("none", "kdtree", "morton"):
        order = receiver_order(pos, nrm, method)
        np.testing.assert_array_equal(np.sort(order), np.arange(len(pos)))
    with pytest.raises(ValueError, match="method"):
        receiver_order(pos, nrm, "random")


def test_pending_overflow_falls_back_to_the_stack(runtime, room):
    """A pending list too short for the scene: by default the gather redoes the batch with the
    stack traversal (same light); without the fallback it is a clear DeviceError."""
    from addon.core.errors import DeviceError

    tree, radiance, pos, nrm = room
    base = Gatherer(runtime, tree, traversal="stack").gather(pos, nrm, radiance)
    tiny = Gatherer(runtime, tree, traversal="chunked_local", chunk_size=16, pending_size=2)
    np.testing.assert_allclose(tiny.gather(pos, nrm, radiance), base, rtol=1e-5, atol=1e-7)
    assert len(tiny.last_fallback) == len(pos)  # the whole gather was redone
    strict = Gatherer(runtime, tree, traversal="chunked_local", chunk_size=16, pending_size=2,
                      fallback_to_stack=False)
    with pytest.raises(DeviceError, match="pending"):
        strict.gather(pos, nrm, radiance)


def test_constant_queue_overflow_finishes_those_receivers_on_the_stack(runtime, room):
    """Queues of 128 with chunks of 16 overflow for some receivers only: those are gathered
    again by the stack traversal (its result and counters exactly), the others keep the chunked
    result; without the fallback it is a clear DeviceError."""
    from addon.core.errors import DeviceError

    tree, radiance, pos, nrm = room
    stack = Gatherer(runtime, tree, traversal="stack", counters=True)
    base = stack.gather(pos, nrm, radiance)
    g = Gatherer(runtime, tree, traversal="chunked_constant", chunk_size=16, pending_size=128,
                 counters=True)
    got = g.gather(pos, nrm, radiance)
    redone = g.last_fallback
    assert 0 < len(redone) < len(pos)  # some fell back, some did not
    # The redone receivers are the stack traversal's own result (same kernel, same inputs).
    np.testing.assert_array_equal(got[redone], base[redone])
    np.testing.assert_array_equal(g.last_counters[:, :4], stack.last_counters[:, :4])
    assert np.abs(got - base).max() < 0.03 * base.max()
    strict = Gatherer(runtime, tree, traversal="chunked_constant", chunk_size=16,
                      pending_size=128, fallback_to_stack=False)
    with pytest.raises(DeviceError, match="pending"):
        strict.gather(pos, nrm, radiance)


def test_bounce_points_cover_every_surfel(room):
    """Bounce gathers run once per flat leaf: every surfel maps to a point of its own leaf that
    faces its way, and there are far fewer points than surfels."""
    from addon.core.cluster_tree import bounce_points

    tree = room[0]
    pos, nrm, surfel_point = bounce_points(tree)
    s = tree.surfels.shape[0]
    assert surfel_point.shape == (s,) and pos.shape[0] < s / 3
    assert set(np.unique(surfel_point)) == set(range(pos.shape[0]))
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1, rtol=1e-5)
    surfel_normal = tree.surfels["normal"][np.argsort(tree.surfel_order)]
    assert np.all(np.sum(nrm[surfel_point] * surfel_normal, axis=1) > 0.8)
    surfel_pos = tree.surfels["position"][np.argsort(tree.surfel_order)]
    leaf_extent = 4 * np.sqrt(tree.surfels["area"].mean())
    assert np.all(np.linalg.norm(pos[surfel_point] - surfel_pos, axis=1) < 4 * leaf_extent)


def test_bounce_points_in_groups_of_flat_nodes(room):
    """With a group size of 16, flat nodes of up to 16 surfels gather once for all of them:
    fewer points than one per leaf, each serving surfels that face its way and share one
    openness; a group of 8 is the leaves' own answer."""
    from addon.core.cluster_tree import bounce_points

    tree = room[0]
    leaf_pos, _, leaf_point = bounce_points(tree)
    np.testing.assert_array_equal(bounce_points(tree, None, 8)[2], leaf_point)
    surfel_pos = tree.surfels["position"][np.argsort(tree.surfel_order)]
    surfel_open = np.where(surfel_pos[:, 0] < np.median(surfel_pos[:, 0]), 0.0, 1.0)
    pos, nrm, surfel_point = bounce_points(tree, surfel_open, 16)
    assert pos.shape[0] < bounce_points(tree, surfel_open)[0].shape[0]
    assert set(np.unique(surfel_point)) == set(range(pos.shape[0]))
    assert np.bincount(surfel_point).max() <= 16
    surfel_normal = tree.surfels["normal"][np.argsort(tree.surfel_order)]
    assert np.all(np.sum(nrm[surfel_point] * surfel_normal, axis=1) > 0.8)
    for point in np.unique(surfel_point):
        assert np.ptp(surfel_open[surfel_point == point]) == 0


def test_bounce_points_split_leaves_that_straddle_a_shell(room):
    """A leaf whose surfels differ in openness (half behind a light panel, half beside it)
    gathers at each of its surfels; leaves of one openness keep their one point."""
    from addon.core.cluster_tree import bounce_points

    tree = room[0]
    shared, _, shared_point = bounce_points(tree)
    s = tree.surfels.shape[0]
    surfel_pos = tree.surfels["position"][np.argsort(tree.surfel_order)]
    # Close the surfels on one side of a plane that cuts through many leaves.
    cut = np.median(surfel_pos[:, 0])
    surfel_open = np.where(surfel_pos[:, 0] < cut, 0.0, 1.0)
    pos, _, surfel_point = bounce_points(tree, surfel_open)
    np.testing.assert_array_equal(bounce_points(tree, np.ones(s))[2], shared_point)
    assert pos.shape[0] > shared.shape[0]
    # Every point serves surfels of one openness, and the split leaves' surfels are their own
    # points (at the surfel).
    for point in np.unique(surfel_point):
        assert np.ptp(surfel_open[surfel_point == point]) == 0
    alone = np.bincount(surfel_point) == 1
    own = alone[surfel_point]
    np.testing.assert_allclose(pos[surfel_point[own]], surfel_pos[own], atol=1e-6)
