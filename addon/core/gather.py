"""The gather: indirect (or emitted) light arriving at shading points from the cluster tree.

How it works
------------
Each receiver renders the tree into a small raster cube aligned with its tangent frame (top
face plus four half side faces, `3 * res^2` pixels), then integrates
E = sum_p L_p * W_p, where W_p is the exact cosine-weighted solid angle of pixel p
(closed-form rectangle integrals below; they sum to pi over the hemisphere, and the plain
solid angles to 2 pi). The traversal and the compositing are in `kernels/gather.cl` and
`kernels/raster.h`; `gather_reference.py` is their numpy twin.

Receivers run in batches (a launch argument, never a recompile) so the caller can cancel and
see progress between them.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .chunks import chunk_layout
from .cl_runtime import FAULT_ENV, Runtime, cl, injected_fault
from .cluster_tree import ClusterTree
from .errors import BakeCancelled, DeviceError
from .reorder import METHODS, receiver_order
from .settings import TRAVERSALS

ERROR_STACK_OVERFLOW = 1
ERROR_PENDING_OVERFLOW = 2


def _top_cos_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of 1 / (1 + a^2 + b^2)^2 (cosine-weighted solid angle, top face)."""
    sa, sb = np.sqrt(1 + a * a), np.sqrt(1 + b * b)
    return 0.5 * (a / sa * np.arctan(b / sa) + b / sb * np.arctan(a / sb))


def _side_cos_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of b / (1 + a^2 + b^2)^2 (cosine-weighted solid angle, side face)."""
    sb = np.sqrt(1 + b * b)
    return -np.arctan(a / sb) / (2 * sb)


def _solid_angle_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of 1 / (1 + a^2 + b^2)^(3/2) (solid angle on any face)."""
    return np.arctan(a * b / np.sqrt(1 + a * a + b * b))


def _rect(fn, a0, a1, b0, b1):
    return fn(a1, b1) - fn(a0, b1) - fn(a1, b0) + fn(a0, b0)


def pixel_bounds(res: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel in kernel order: face, a0, a1, b0, b1 (float64 arrays of length 3 res^2)."""
    if res % 2:
        raise ValueError(f"res: must be even, got {res}")
    d = 2.0 / res
    faces, a0, b0 = [], [], []
    for face in range(5):
        rows = res if face == 0 else res // 2
        bmin = -1.0 if face == 0 else 0.0
        j, i = np.meshgrid(np.arange(rows), np.arange(res), indexing="ij")
        faces.append(np.full(i.size, face))
        a0.append(-1.0 + i.reshape(-1) * d)
        b0.append(bmin + j.reshape(-1) * d)
    face = np.concatenate(faces)
    a0, b0 = np.concatenate(a0), np.concatenate(b0)
    return face, a0, a0 + d, b0, b0 + d


def pixel_weights(res: int) -> np.ndarray:
    """Exact cosine-weighted solid angle of each raster-cube pixel, float64 (3 res^2,)."""
    face, a0, a1, b0, b1 = pixel_bounds(res)
    top = _rect(_top_cos_integral, a0, a1, b0, b1)
    side = _rect(_side_cos_integral, a0, a1, b0, b1)
    return np.where(face == 0, top, side)


def pixel_solid_angles(res: int) -> np.ndarray:
    """Exact solid angle of each raster-cube pixel, float64 (3 res^2,)."""
    _, a0, a1, b0, b1 = pixel_bounds(res)
    return _rect(_solid_angle_integral, a0, a1, b0, b1)


COUNTER_NAMES = ("nodes_visited", "far_splats", "mid_splats", "near_splats", "chunks_loaded",
                 "group_union_bits")
UNION_BITS = 65536


def group_union(bits_set: np.ndarray) -> np.ndarray:
    """Visited-node union per work-group from its bitmap's set bits (linear counting)."""
    frac = np.minimum(np.asarray(bits_set, np.float64) / UNION_BITS, 1 - 1e-9)
    return -UNION_BITS * np.log1p(-frac)


class Gatherer:
    """Gathers at arbitrary points against one `ClusterTree` on one device.

    The tree's geometry is uploaded once; `gather()` takes new surfel radiances each call
    (one per bounce) and recomputes the node power sums.

    | option | meaning | default |
    |---|---|---|
    | `traversal` | `auto`, `stack` (private stack) or `chunked_local` (seed's chunks) | `auto` |
    | `reorder` | receiver dispatch order: `none`, `kdtree`, `morton` (reorder.py) | `morton` |
    | `chunk_size` | nodes per chunk for the chunked traversal | 64 |
    | `local_size` | work-group size | 8 on CPUs; on GPUs 128 chunked, 64 stack |
    | `counters` | also return per-receiver counters (COUNTER_NAMES) | False |
    """

    def __init__(self, rt: Runtime, tree: ClusterTree, *, res: int = 8,
                 max_solid_angle: float = 0.03, offset: float = 1e-4,
                 batch_size: int | None = None, local_size: int | None = None,
                 stack_size: int | None = None, completeness_test: bool = False,
                 traversal: str = "auto", reorder: str = "morton", chunk_size: int = 64,
                 pending_size: int = 384, chunk_order: str = "depth_first",
                 counters: bool = False, fallback_to_stack: bool = True):
        if traversal not in TRAVERSALS:
            raise ValueError(f"traversal: expected one of {TRAVERSALS}, got {traversal!r}")
        if traversal == "auto":  # fastest measured on each kind of device (BENCHMARKS.md)
            traversal = "chunked_local" if rt.info.is_gpu else "stack"
        if reorder not in METHODS:
            raise ValueError(f"reorder: expected one of {METHODS}, got {reorder!r}")
        self.rt = rt
        self.tree = tree
        self.res = int(res)
        self.max_solid_angle = float(max_solid_angle)
        self.offset = float(offset)
        self.traversal = traversal
        self.reorder = reorder
        self.counters = bool(counters)
        self.fallback_to_stack = bool(fallback_to_stack)
        # Work-group sizes measured fastest (BENCHMARKS.md): 128 chunked / 64 stack on GPUs.
        gpu_local = 128 if traversal == "chunked_local" else 64
        self.local_size = int(local_size or (gpu_local if rt.info.is_gpu else 8))
        # Per-receiver state is bounded (raster cube, stack, pending list); a batch is as many
        # receivers as keep the outputs small next to the device's allocation limit.
        self.batch_size = int(batch_size or max(self.local_size, min(
            1 << 18, rt.info.max_alloc_bytes // 4096) // self.local_size * self.local_size))
        # Two entries per level suffice for the depth-first stack of a binary tree; the chunked
        # traversal also starts each chunk with up to all of its pending nodes on the stack.
        extra = int(pending_size) if traversal == "chunked_local" else 0
        self.stack_size = int(stack_size or max(16, 2 * tree.depth + 4) + extra)
        defines = {"RES": self.res, "STACK_SIZE": self.stack_size,
                   "PBGI_COUNTERS": int(self.counters)}
        if completeness_test:  # kernel test mode: sum of reached areas instead of light
            defines["PBGI_COMPLETENESS"] = 1
        nodes = tree.nodes
        self.layout = None
        if traversal == "chunked_local":
            self.layout = chunk_layout(tree.nodes, tree.topology.node_level, chunk_size)
            nodes = self.layout.nodes
            if chunk_order not in ("depth_first", "sweep"):
                raise ValueError(f"chunk_order: expected 'depth_first' or 'sweep', got "
                                 f"{chunk_order!r}")
            defines.update(CHUNK_MAX=max(1, self.layout.max_chunk_nodes),
                           PENDING_SIZE=int(pending_size),
                           CHUNK_ORDER_SWEEP=int(chunk_order == "sweep"))
            self.chunk_bufs = (rt.to_device(self.layout.node_chunk),
                               rt.to_device(self.layout.chunk_begin))
        name = "gather" if traversal == "stack" else "gather_chunked_local"
        self.kernel = rt.kernel("gather.cl", name, defines)
        self.nodes_buf = rt.to_device(nodes)
        self.surfels_buf = rt.to_device(tree.surfels)
        self.weights_buf = rt.to_device(np.concatenate(
            [pixel_weights(self.res), pixel_solid_angles(self.res)]).astype(np.float32))
        self.device_bytes = nodes.nbytes + tree.surfels.nbytes  # grows with each gather's inputs
        self.last_counters: np.ndarray | None = None
        self.last_order_seconds = 0.0
        self.last_kernel_seconds = 0.0
        self._order_key: tuple | None = None
        self._order = np.zeros(0, np.int64)
        self._fallback: Gatherer | None = None
        self._options = dict(res=res, max_solid_angle=max_solid_angle, offset=offset,
                             batch_size=batch_size, local_size=local_size,
                             completeness_test=completeness_test, reorder=reorder,
                             counters=counters)

    def gather(self, position: np.ndarray, normal: np.ndarray, surfel_radiance: np.ndarray, *,
               cancel: Callable[[], bool] | None = None,
               progress: Callable[[float], None] | None = None) -> np.ndarray:
        """E / pi at each point (float32 (N, 3)) from surfels of radiance `surfel_radiance`.

        `position`, `normal`: float (N, 3) world space; `surfel_radiance`: float (S, 3) in
        surfel order (the tree permutes it). With `counters`, `last_counters` holds int32
        (N, 6) per point (COUNTER_NAMES), in the points' order.
        """
        rt = self.rt
        n = int(position.shape[0])
        out = np.zeros((n, 3), np.float32)
        if n == 0:
            return out
        t0 = time.perf_counter()
        # Bounces gather at the same points: sort them once. The cache keeps the arrays it was
        # computed for alive, so their ids cannot be reused by other arrays meanwhile.
        if self._order_key is None or self._order_key[0] is not position \
                or self._order_key[1] is not normal:
            self._order = receiver_order(position, normal, self.reorder)
            self._order_key = (position, normal)
        order = self._order
        self.last_order_seconds = time.perf_counter() - t0
        power = self.tree.node_power(surfel_radiance)
        if self.layout is not None:
            power = power[self.layout.node_order]
        radiance_tree = np.ascontiguousarray(
            np.asarray(surfel_radiance, np.float32)[self.tree.surfel_order])
        power_buf = rt.to_device(power)
        radiance_buf = rt.to_device(radiance_tree)
        pos_buf = rt.to_device(np.asarray(position, np.float32)[order])
        nrm_buf = rt.to_device(np.asarray(normal, np.float32)[order])
        error = np.zeros(1, np.int32)
        error_buf = rt.to_device(error)
        out_buf = rt.empty(self.batch_size * 3 * 4)
        ncounters = len(COUNTER_NAMES)
        counters_buf = rt.empty(self.batch_size * ncounters * 4 if self.counters else 4)
        counters = np.zeros((n, ncounters), np.int32) if self.counters else None
        extra = self.chunk_bufs if self.layout is not None else ()
        result = np.empty((n, 3), np.float32)
        self.device_bytes = (self.nodes_buf.size + self.surfels_buf.size + power_buf.size
                             + radiance_buf.size + pos_buf.size + nrm_buf.size + out_buf.size
                             + counters_buf.size)
        rt.queue.finish()
        t_kernel = time.perf_counter()
        done = 0
        while done < n:
            if cancel is not None and cancel():
                raise BakeCancelled("Bake cancelled")
            count = min(self.batch_size, n - done)
            global_size = -(-count // self.local_size) * self.local_size
            try:
                if injected_fault("launch", rt.info):
                    raise cl.Error(f"OUT_OF_RESOURCES (injected by {FAULT_ENV})")
                self.kernel(rt.queue, (global_size,), (self.local_size,), np.int32(done),
                            np.int32(count), pos_buf, nrm_buf, self.nodes_buf, power_buf,
                            self.surfels_buf, radiance_buf, self.weights_buf,
                            np.float32(self.max_solid_angle), np.float32(self.offset), out_buf,
                            counters_buf, error_buf, *extra)
                cl.enqueue_copy(rt.queue, result[done:done + count], out_buf)
                if counters is not None:
                    cl.enqueue_copy(rt.queue, counters[done:done + count], counters_buf)
            except cl.Error as exc:
                raise DeviceError(f"Gather kernel failed on {rt.info.label}: {exc}") from exc
            done += count
            if progress is not None:
                progress(done / n)
        cl.enqueue_copy(rt.queue, error, error_buf)
        self.last_kernel_seconds = time.perf_counter() - t_kernel
        if error[0] & ERROR_STACK_OVERFLOW:
            raise DeviceError(f"Gather traversal stack overflowed ({self.stack_size} entries)")
        if error[0] & ERROR_PENDING_OVERFLOW:
            if not self.fallback_to_stack:
                raise DeviceError("Chunked gather: a receiver's pending list overflowed; use "
                                  "the stack traversal or a larger pending_size")
            # Rare deep frontiers: the stack traversal gives the same light, so redo it there.
            if self._fallback is None:
                self._fallback = Gatherer(self.rt, self.tree, traversal="stack",
                                          **self._options)
            result = self._fallback.gather(position, normal, surfel_radiance, cancel=cancel)
            self.last_counters = self._fallback.last_counters
            return result
        out[order] = result
        if counters is not None:
            self.last_counters = np.empty_like(counters)
            self.last_counters[order] = counters
        return out
