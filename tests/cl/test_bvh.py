"""TriangleBVH: record layout against kernels/bvh.h, tree invariants, and `bvh_occluded` against
brute force on random triangle soups."""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from addon.core.bvh import LEAF_SIZE, TriangleBVH
from addon.core.cl_runtime import expand_includes
from addon.core.direct import BVH_HIT_TIE
from addon.core.records import BVH_ERROR_STACK as PBGI_ERROR_BVH_STACK
from addon.core.records import BVH_NODE_DTYPE
from addon.core.scene import SceneArrays

TEST_SOURCE = r"""
#include "bvh.h"

__kernel void bvh_layout(__global int *out)
{
    BvhNode n;
    const __private char *base = (const __private char *)&n;
    out[0] = (int)sizeof(BvhNode);
    out[1] = (int)((const __private char *)&n.lo - base);
    out[2] = (int)((const __private char *)&n.first - base);
    out[3] = (int)((const __private char *)&n.hi - base);
    out[4] = (int)((const __private char *)&n.count - base);
}

__kernel void occluded(__global const float *org, __global const float *dir,
                       __global const float *tmax, __global const BvhNode *nodes,
                       const int node_count, __global const float4 *tris,
                       __global int *out, __global int *error)
{
    const int i = get_global_id(0);
    out[i] = bvh_occluded(vload3(i, org), vload3(i, dir), tmax[i], nodes, node_count, tris,
                          error);
}
"""

_PROGRAMS: dict = {}


def _program(rt, stack_size: int = 64):
    key = (id(rt.context), stack_size)
    if key not in _PROGRAMS:
        options = list(rt.build_options({"BVH_STACK_SIZE": stack_size,
                                         "BVH_HIT_TIE": f"{BVH_HIT_TIE!r}f"}))
        _PROGRAMS[key] = cl.Program(rt.context, expand_includes(TEST_SOURCE)).build(
            options=options)
    return _PROGRAMS[key]


def soup_scene(rng, count: int, size: float = 0.3) -> SceneArrays:
    """`count` random triangles of about `size` scattered in the unit cube."""
    centers = rng.uniform(0, 1, (count, 1, 3))
    verts = (centers + rng.normal(0, size / 2, (count, 3, 3))).astype(np.float32)
    return SceneArrays(verts, np.zeros_like(verts), np.zeros(count, np.int32),
                       np.full((1, 3), 0.5, np.float32), np.zeros((1, 3), np.float32))


def gpu_occluded(rt, bvh: TriangleBVH, org, direction, tmax, stack_size: int = 64):
    """(occluded int32 (R,), error flag) from the test kernel."""
    kern = cl.Kernel(_program(rt, stack_size), "occluded")
    r = org.shape[0]
    d_out = rt.empty(4 * r)
    d_err = rt.empty(4)
    cl.enqueue_copy(rt.queue, d_err, np.zeros(1, np.int32))
    kern(rt.queue, (r,), None, rt.to_device(org.astype(np.float32)),
         rt.to_device(direction.astype(np.float32)), rt.to_device(tmax.astype(np.float32)),
         rt.to_device(bvh.nodes), np.int32(bvh.node_count), rt.to_device(bvh.triangles),
         d_out, d_err)
    return rt.read(d_out, np.int32, (r,)), int(rt.read(d_err, np.int32, (1,))[0])


def brute_force(org, direction, tmax, verts, eps: float):
    """bool (R,): any hit with barycentric and distance margins shrunk (eps > 0) or grown
    (eps < 0) by |eps|, in float64, every ray against every triangle."""
    v = verts.astype(np.float64)
    v0, e1, e2 = v[None, :, 0], v[None, :, 1] - v[None, :, 0], v[None, :, 2] - v[None, :, 0]
    o = org.astype(np.float64)[:, None]
    d = direction.astype(np.float64)[:, None]
    pv = np.cross(d, e2)
    det = np.sum(e1 * pv, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tv = o - v0
        u = np.sum(tv * pv, axis=-1) * inv
        qv = np.cross(tv, e1)
        w = np.sum(d * qv, axis=-1) * inv
        t = np.sum(e2 * qv, axis=-1) * inv
    scale = np.linalg.norm(d, axis=-1)
    ok = ((det != 0) & (u >= eps) & (w >= eps) & (u + w <= 1 - eps)
          & (t * scale > eps) & (t * scale < tmax[:, None] * scale - eps))
    return ok.any(axis=1)


def test_node_record_matches_c_struct(runtime):
    kern = cl.Kernel(_program(runtime), "bvh_layout")
    d_out = runtime.empty(4 * 5)
    kern(runtime.queue, (1,), None, d_out)
    got = runtime.read(d_out, np.int32, (5,))
    fields = BVH_NODE_DTYPE.fields
    want = [BVH_NODE_DTYPE.itemsize] + [fields[k][1] for k in ("lo", "first", "hi", "count")]
    assert got.tolist() == want


@pytest.mark.parametrize("count", [1, 2, 5, 37, 400])
def test_tree_invariants(count):
    rng = np.random.default_rng(count)
    scene = soup_scene(rng, count)
    bvh = TriangleBVH.build(scene)
    nodes = bvh.nodes
    assert sorted(bvh.triangle_order.tolist()) == list(range(count))
    tv = scene.triangle_vertices[bvh.triangle_order]
    np.testing.assert_array_equal(bvh.triangles[:, 0, :3], tv[:, 0])
    np.testing.assert_allclose(bvh.triangles[:, 0, :3] + bvh.triangles[:, 1, :3], tv[:, 1],
                               atol=1e-6)
    np.testing.assert_allclose(bvh.triangles[:, 0, :3] + bvh.triangles[:, 2, :3], tv[:, 2],
                               atol=1e-6)
    leaf = nodes["count"] > 0
    assert np.all(nodes["count"][leaf] <= LEAF_SIZE)
    # Leaves partition the triangles: each one is in exactly one leaf.
    seen = np.zeros(count, int)
    for first, n in zip(nodes["first"][leaf], nodes["count"][leaf]):
        seen[first:first + n] += 1
    assert np.all(seen == 1)
    for k in np.flatnonzero(leaf):
        first, n = nodes["first"][k], nodes["count"][k]
        pts = tv[first:first + n].reshape(-1, 3)
        assert np.all(pts >= nodes["lo"][k]) and np.all(pts <= nodes["hi"][k])
    for k in np.flatnonzero(~leaf):
        c = nodes["first"][k]
        assert c > k  # children after parents: the stack traversal needs no other order
        for child in (c, c + 1):
            assert np.all(nodes["lo"][child] >= nodes["lo"][k])
            assert np.all(nodes["hi"][child] <= nodes["hi"][k])
    assert bvh.depth <= int(np.ceil(np.log2(max(count, 1)))) + 1


@pytest.mark.parametrize("seed,count", [(0, 1), (1, 7), (2, 60), (3, 500)])
def test_occlusion_matches_brute_force(runtime, seed, count):
    rng = np.random.default_rng(seed)
    scene = soup_scene(rng, count, size=0.4 if count < 50 else 0.15)
    bvh = TriangleBVH.build(scene)
    rays = 4000
    org = rng.uniform(-0.3, 1.3, (rays, 3))
    direction = rng.normal(size=(rays, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    direction *= rng.uniform(0.5, 2.0, (rays, 1))  # any length: t is in its units
    tmax = np.where(rng.uniform(size=rays) < 0.3, 1e30, rng.uniform(0.05, 2.0, rays))
    got, err = gpu_occluded(runtime, bvh, org, direction, tmax)
    assert err == 0
    sure_hit = brute_force(org, direction, tmax, scene.triangle_vertices, 1e-5)
    maybe_hit = brute_force(org, direction, tmax, scene.triangle_vertices, -1e-5)
    assert np.all(got[sure_hit] == 1)
    assert np.all(got[~maybe_hit] == 0)
    # The random rays must exercise both outcomes, or the test proves little.
    assert 0 < sure_hit.sum() < rays


def test_empty_scene_never_occludes(runtime):
    scene = SceneArrays(np.zeros((0, 3, 3), np.float32), np.zeros((0, 3, 3), np.float32),
                        np.zeros(0, np.int32), np.full((1, 3), 0.5, np.float32),
                        np.zeros((1, 3), np.float32))
    bvh = TriangleBVH.build(scene)
    assert bvh.node_count == 0 and bvh.depth == 0
    org = np.zeros((8, 3))
    direction = np.tile([0.0, 0.0, 1.0], (8, 1))
    got, err = gpu_occluded(runtime, bvh, org, direction, np.full(8, 1e30))
    assert err == 0 and not got.any()


def test_stack_overflow_sets_the_error_flag(runtime):
    rng = np.random.default_rng(5)
    scene = soup_scene(rng, 300, size=0.6)  # big overlapping triangles: both children hit
    bvh = TriangleBVH.build(scene)
    org = np.tile([0.5, 0.5, -1.0], (64, 1)) + rng.normal(0, 0.01, (64, 3))
    direction = np.tile([0.0, 0.0, 1.0], (64, 1))
    _, err = gpu_occluded(runtime, bvh, org, direction, np.full(64, 1e30), stack_size=1)
    assert err == PBGI_ERROR_BVH_STACK
    _, err = gpu_occluded(runtime, bvh, org, direction, np.full(64, 1e30))
    assert err == 0
