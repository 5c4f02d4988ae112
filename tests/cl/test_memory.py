"""Device memory (issue 6, item 4): the runtime counts its buffers, receivers run in batches
sized from the device's limits (same values as without the limits), and a tree that cannot
fit is refused with a clear error before anything is allocated.

The limits are pretended: a fresh `Runtime` on the real device with its `info` replaced by one
whose `max_mem_alloc_size` and global memory are tiny.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from addon.core.bake import bake
from addon.core.cl_runtime import Runtime
from addon.core.cluster_tree import build_cluster_tree
from addon.core.direct import back_face_fraction, direct_light
from addon.core.errors import DeviceError, PbgiError
from addon.core.gather import Gatherer
from addon.core.scene import Receivers
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels
from geometry import make_scene, quad

RECEIVERS = 40_000
MAX_ALLOC = 64 * 1024  # below one array of the receivers' positions (12 bytes each)
SETTINGS = BakeSettings(surfel_budget=600, bounces=2, use_direct=True, world_samples=16,
                        light_samples=4)


def limited(runtime: Runtime, max_alloc: int, budget: int) -> Runtime:
    """A fresh runtime on `runtime`'s device that believes it has `max_alloc` bytes per buffer
    and `budget` bytes for a bake in all."""
    rt = Runtime(runtime.info.id)
    share = rt.memory_budget / rt.info.global_mem_bytes
    rt.info = dataclasses.replace(rt.info, max_alloc_bytes=int(max_alloc),
                                  global_mem_bytes=int(budget / share) + 1)
    return rt


@pytest.fixture(scope="module")
def room():
    """A floor and a wall under a glowing ceiling panel, a grey world, and many receivers
    spread over the floor."""
    floor = quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 12)
    wall = quad((0, 1, 0.5), (1, 0, 0), (0, 0, 0.5), 8)
    panel = quad((0, 0, 1), (0.3, 0, 0), (0, -0.3, 0), 2)
    scene = make_scene([(floor, (0.8, 0.8, 0.8), (0, 0, 0)), (wall, (0.9, 0.2, 0.2), (0, 0, 0)),
                        (panel, (0, 0, 0), (5, 5, 5))], world=(0.2, 0.3, 0.4))
    rng = np.random.default_rng(6)
    pos = np.column_stack([rng.uniform(-0.95, 0.95, (RECEIVERS, 2)),
                           np.zeros(RECEIVERS)]).astype(np.float32)
    nrm = np.tile(np.float32([0, 0, 1]), (RECEIVERS, 1))
    return scene, Receivers(pos, nrm, np.full((RECEIVERS, 3), 0.8, np.float32))


def test_accounting_counts_live_and_peak_bytes(runtime):
    rt = Runtime(runtime.info.id)
    a = rt.to_device(np.zeros(1000, np.float32))
    b = rt.empty(600)
    assert (rt.device_bytes, rt.device_bytes_peak) == (4600, 4600)
    del a
    assert (rt.device_bytes, rt.device_bytes_peak) == (600, 4600)
    rt.reset_peak()
    assert rt.device_bytes_peak == 600
    del b
    assert rt.device_bytes == 0


def test_batch_items_respects_both_limits(runtime):
    rt = limited(runtime, 1200, 10_000)
    assert rt.batch_items([12, 12]) == 100  # one buffer of 12-byte items fits 1200 bytes
    assert rt.batch_items([4, 4], multiple=8, cap=64) == 64
    with pytest.raises(DeviceError, match="max_mem_alloc_size"):
        rt.batch_items([5000])
    rt = limited(runtime, 1 << 20, 10_000)
    assert rt.batch_items([100, 100], multiple=8) == 48  # 10_000 / 200, rounded down to 8
    assert rt.batch_items([4], reserved=9_000) == 250
    held = rt.empty(1000)
    assert rt.batch_items([4], reserved=8_000) == 250  # what is held counts too
    del held
    with pytest.raises(DeviceError, match="Not even 1 items"):
        rt.batch_items([4], reserved=10_000)


def test_oversized_buffer_is_refused_before_the_driver(runtime):
    rt = limited(runtime, 1024, 1 << 20)
    with pytest.raises(DeviceError, match="max_mem_alloc_size"):
        rt.empty(2048)
    assert rt.device_bytes_peak == 0


def test_bake_in_batches_gives_the_same_values(runtime, room):
    """Receivers (and surfels as gather and direct-light points) far beyond one buffer of the
    pretend device: batched, the bake gives the very same values, and the device never holds
    more than its budget."""
    scene, rec = room
    assert 12 * RECEIVERS > 4 * MAX_ALLOC
    free = Runtime(runtime.info.id)
    expected = bake(scene, rec, SETTINGS, runtime=free).rgb
    budget = free.device_bytes_peak // 2  # the whole bake needed twice this at once
    small = limited(runtime, MAX_ALLOC, budget)
    got = bake(scene, rec, SETTINGS, runtime=small).rgb
    np.testing.assert_array_equal(got, expected)
    assert 0 < small.device_bytes_peak <= budget < free.device_bytes_peak
    assert small.device_bytes == 0  # every buffer freed with the bake


@pytest.mark.parametrize("traversal,count", [("stack", RECEIVERS), ("chunked_local", RECEIVERS),
                                             ("chunked_constant", 2_000)])
def test_every_traversal_batches_within_the_limits(runtime, room, traversal, count):
    scene, rec = room
    tree = build_cluster_tree(make_surfels(scene, BakeSettings(surfel_budget=300)))
    radiance = np.random.default_rng(1).uniform(0, 1, (tree.surfels.shape[0], 3))
    pos, nrm = rec.position[:count], rec.normal[:count]
    expected = Gatherer(Runtime(runtime.info.id), tree, traversal=traversal).gather(
        pos, nrm, radiance)
    small = limited(runtime, 160 * 1024, 1 << 20)
    g = Gatherer(small, tree, traversal=traversal)
    got = g.gather(pos, nrm, radiance)
    np.testing.assert_array_equal(got, expected)
    assert small.device_bytes_peak <= small.memory_budget
    if traversal == "chunked_constant":  # its per-receiver state, a cube and a queue each
        assert g.batch_size < count


def test_direct_light_batches_within_the_limits(runtime, room):
    scene, rec = room
    expected = direct_light(runtime, scene, rec.position, rec.normal, SETTINGS)
    back = back_face_fraction(runtime, scene, rec.position, rec.normal)
    small = limited(runtime, MAX_ALLOC, 1 << 20)
    np.testing.assert_array_equal(
        direct_light(small, scene, rec.position, rec.normal, SETTINGS), expected)
    np.testing.assert_array_equal(
        back_face_fraction(small, scene, rec.position, rec.normal), back)
    assert small.device_bytes_peak <= small.memory_budget


@pytest.mark.parametrize("max_alloc,budget,words", [
    (8 * 1024, 1 << 30, "max_mem_alloc_size"),  # one buffer of the tree is too big
    (1 << 30, 32 * 1024, "a bake may use"),  # all of the tree is too big
])
def test_tree_too_big_is_refused_before_allocating(runtime, room, max_alloc, budget, words):
    scene, rec = room
    small = limited(runtime, max_alloc, budget)
    with pytest.raises(PbgiError, match=words) as info:
        bake(scene, rec, SETTINGS, runtime=small)
    message = str(info.value)
    assert "cluster tree" in message and "surfel budget" in message.lower()
    assert runtime.info.name in message
    assert small.device_bytes_peak == 0  # refused before the first buffer


def test_bvh_too_big_is_refused_before_allocating(runtime, room):
    scene, rec = room
    small = limited(runtime, 1024, 1 << 30)
    with pytest.raises(PbgiError, match="shadow-ray BVH .* max_mem_alloc_size"):
        direct_light(small, scene, rec.position[:10], rec.normal[:10], SETTINGS)
    assert small.device_bytes_peak == 0
