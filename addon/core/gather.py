"""The gather: indirect (or emitted) light arriving at shading points from the cluster tree.

How it works
------------
Each receiver renders the tree into a small raster cube aligned with its tangent frame (top
face plus four half side faces, `3 * res^2` pixels), then integrates
E = sum_p L_p * W_p, where W_p is the exact cosine-weighted solid angle of pixel p
(closed-form rectangle integrals, `raster_cube.py`; they sum to pi over the hemisphere, and
the plain solid angles to 2 pi). The traversal and the compositing are in `kernels/gather.cl` and
`kernels/raster.h`; `gather_reference.py` is their numpy twin.

Receivers run in batches (a launch argument, never a recompile) so the caller can cancel and
see progress between them. A batch's positions and normals are uploaded, and its results read
back, batch by batch, into buffers sized from the device (`Runtime.batch_items`): any number of
receivers fits. The tree, its surfels and their power stay whole on the device (every receiver
may visit any node); `Gatherer` refuses, before allocating, a tree that does not fit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .chunks import chunk_layout
from .cl_runtime import Runtime
from .cluster_tree import LEAF_SIZE, ClusterTree
from .errors import DeviceError, raise_if_cancelled
from .gather_constant import ConstantChunks
from .gather_rules import kernel_defines
from .kdtree import kd_node_total
from .raster_cube import pixel_table
from .records import COUNTER_NAMES, NODE_DTYPE, POWER_FLOATS, SURFEL_DTYPE, receiver_normals
from .records import GATHER_ERROR_PENDING_OVERFLOW as ERROR_PENDING_OVERFLOW
from .records import GATHER_ERROR_STACK_OVERFLOW as ERROR_STACK_OVERFLOW
from .reorder import METHODS, receiver_order
from .settings import TRAVERSALS

BATCH_CAP = 1 << 18  # receivers per launch at most: cancel and progress stay responsive
TOO_BIG_FIX = ("Lower the surfel budget (Quality > Surfel Budget, BakeSettings.surfel_budget) "
               "or use a device with more memory.")


class Gatherer(ConstantChunks):
    """Gathers at arbitrary points against one `ClusterTree` on one device.

    The tree's geometry is uploaded once; `gather()` takes new surfel radiances each call
    (one per bounce) and recomputes the node power sums.

    | option | meaning | default |
    |---|---|---|
    | `traversal` | `auto`, `stack`, `chunked_local`, `chunked_constant` (below) | `auto` |
    | `reorder` | receiver dispatch order: `none`, `kdtree`, `morton` (reorder.py) | `morton` |
    | `chunk_size` | nodes per chunk for the chunked traversals | 64 |
    | `pending_size` | deferred nodes per receiver: 384 `chunked_local`, 1024 constant | None |
    | `local_size` | work-group size | 8 on CPUs; on GPUs 128 chunked, 64 stack |
    | `counters` | also return per-receiver counters (COUNTER_NAMES) | False |
    | `cube_half` | raster cube coverages and colors as half floats (raster.h CUBE_HALF) | False |
    | `cube_parts` | work-items per receiver, each drawing some pixel rows (stack only) | auto |

    `cube_parts` (raster.h CUBE_PARTS; None: `auto_cube_parts`) gives the same light in
    parts: each part walks the whole tree and keeps only its rows of the cube.

    `chunked_constant` is the paper's variant: one launch per chunk, the chunk's nodes and power
    bound as `__constant` buffers, the receivers' raster cubes and deferred-node queues kept in
    global memory between launches (`_gather_constant`).
    """

    def __init__(self, rt: Runtime, tree: ClusterTree, *, res: int = 8,
                 max_solid_angle: float = 0.03, offset: float = 1e-4,
                 batch_size: int | None = None, local_size: int | None = None,
                 stack_size: int | None = None, completeness_test: bool = False,
                 traversal: str = "auto", reorder: str = "morton", chunk_size: int = 64,
                 pending_size: int | None = None, chunk_order: str = "depth_first",
                 counters: bool = False, fallback_to_stack: bool = True,
                 occlusion: bool = False, cube_half: bool = False,
                 cube_parts: int | None = None):
        if traversal not in TRAVERSALS:
            raise ValueError(f"traversal: expected one of {TRAVERSALS}, got {traversal!r}")
        if traversal == "auto":
            # The stack traversal on every device: one answer whatever the device, and the
            # most accurate one. The chunked traversals draw in another order (nodes deferred
            # to later chunks), which the depth layers of the raster cube are sensitive to:
            # on the H100 the interior's first bounce read 7.70% against Cycles with
            # chunked_local, 6.62% with the stack, for 2x the speed at 500k receivers and
            # none below 10k (BENCHMARKS.md, issue 11).
            traversal = "stack"
        if reorder not in METHODS:
            raise ValueError(f"reorder: expected one of {METHODS}, got {reorder!r}")
        if cube_parts is not None:
            cube_parts = int(cube_parts)
            if cube_parts < 1 or (3 * int(res)) % cube_parts:
                raise ValueError(f"cube_parts: expected a divisor of 3 * res = {3 * int(res)},"
                                 f" got {cube_parts}")
            if cube_parts > 1 and traversal != "stack":
                raise ValueError(f"cube_parts: the {traversal} traversal draws whole cubes "
                                 f"(cube_parts=1), got {cube_parts}")
        elif traversal != "stack":
            cube_parts = 1
        self.cube_parts = cube_parts  # None: per gather, `auto_cube_parts`
        self.last_cube_parts = 1
        self.rt = rt
        self.tree = tree
        self.res = int(res)
        self.max_solid_angle = float(max_solid_angle)
        self.offset = float(offset)
        self.traversal = traversal
        self.reorder = reorder
        self.counters = bool(counters)
        self.fallback_to_stack = bool(fallback_to_stack)
        if pending_size is None:
            pending_size = 1024 if traversal == "chunked_constant" else 384
        self.pending_size = int(pending_size)
        self.local_size = int(local_size or default_local_size(traversal, rt.info.is_gpu))
        # Per-receiver state is bounded (raster cube, stack, pending list); a batch is as many
        # receivers as keep the outputs small next to the device's allocation limit, and at
        # most what fits the device's memory next to the tree (`_batch_capacity`, per gather).
        self.batch_size = int(batch_size or max(self.local_size, min(
            BATCH_CAP, rt.info.max_alloc_bytes // 4096) // self.local_size * self.local_size))
        # Two entries per level suffice for the depth-first stack of a binary tree; the chunked
        # traversal also starts each chunk with up to all of its pending nodes on the stack.
        extra = int(pending_size) if traversal == "chunked_local" else 0
        self.stack_size = int(stack_size or max(16, 2 * tree.depth + 4) + extra)
        defines = {"RES": self.res, "STACK_SIZE": self.stack_size,
                   "PBGI_COUNTERS": int(self.counters), **kernel_defines()}
        if completeness_test:  # kernel test mode: sum of reached areas instead of light
            defines["PBGI_COMPLETENESS"] = 1
        if occlusion:  # the AO bake: the uncovered fraction of the hemisphere, not light
            defines["PBGI_OCCLUSION"] = 1
        self.occlusion = bool(occlusion)
        self.cube_half = bool(cube_half)
        if cube_half:  # raster.h CUBE_HALF: coverage and colors in half floats (an experiment)
            defines["CUBE_HALF"] = 1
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
        weights = pixel_table(self.res)
        resident = self._resident_bytes(weights.nbytes)
        if traversal == "chunked_constant":  # checks and allocates its own records
            self._init_constant(defines, chunk_size, batch_size, resident)
            nodes = self.layout.nodes
        else:
            resident.update(tree_bytes(nodes.shape[0]))
            if self.layout is not None:
                resident.update(**{"chunk map": self.layout.node_chunk.nbytes,
                                   "chunk ranges": self.layout.chunk_begin.nbytes})
            self._check_fits(resident, sum(self._receiver_bytes(MAX_AUTO_PARTS))
                             * self.local_size)
            if self.layout is not None:
                self.chunk_bufs = (rt.to_device(self.layout.node_chunk),
                                   rt.to_device(self.layout.chunk_begin))
        self._kernel_name = {"stack": "gather", "chunked_local": "gather_chunked_local",
                             "chunked_constant": "gather_chunked_constant"}[traversal]
        self._defines = defines
        self._kernels: dict[int, object] = {}
        self.kernel = self.kernel_for(self.cube_parts or 1)
        # The constant traversal reads its nodes from the padded chunk blocks only.
        self.nodes_buf = rt.to_device(nodes) if traversal != "chunked_constant" else None
        self.surfels_buf = rt.to_device(tree.surfels)
        self.weights_buf = rt.to_device(weights)
        self.device_bytes = nodes.nbytes + tree.surfels.nbytes  # grows with each gather's inputs
        self.last_counters: np.ndarray | None = None
        self.last_order_seconds = 0.0
        self.last_kernel_seconds = 0.0
        # int64, the points of the last gather that the stack traversal redid (overflows)
        self.last_fallback = np.zeros(0, np.int64)
        self.last_launches = 0  # chunk launches of the last gather (chunked_constant)
        self.last_draw_chunks = 0  # (receiver, chunk) pairs that drew (constant, counters)
        self._order_key: tuple | None = None
        self._order = np.zeros(0, np.int64)
        self._fallback: Gatherer | None = None
        self._options = dict(res=res, max_solid_angle=max_solid_angle, offset=offset,
                             batch_size=batch_size, local_size=local_size,
                             completeness_test=completeness_test, reorder=reorder,
                             counters=counters, occlusion=occlusion, cube_half=cube_half,
                             cube_parts=1)

    def _resident_bytes(self, weights_bytes: int) -> dict[str, int]:
        """Bytes of what stays on the device for every gather, common to all traversals."""
        return surfel_bytes(self.tree.surfels.shape[0], weights_bytes)

    def kernel_for(self, parts: int):
        """The traversal's kernel with the raster cube in `parts` parts (built once each)."""
        if parts not in self._kernels:
            self._kernels[parts] = self.rt.kernel("gather.cl", self._kernel_name,
                                                  {**self._defines, "CUBE_PARTS": parts})
        return self._kernels[parts]

    def parts_for(self, n: int) -> int:
        """Cube parts for a gather at `n` points: the option, else `auto_cube_parts`."""
        if self.cube_parts is not None:
            return self.cube_parts
        return auto_cube_parts(self.rt.info.is_gpu, self.res, n)

    def _receiver_bytes(self, parts: int = 1) -> list[int]:
        """Device bytes per receiver of a batch, per buffer (stack and chunked_local): its
        position, normals, and a result (and counters) row per cube part."""
        return receiver_bytes(parts, self.counters)

    def _check_fits(self, resident: dict[str, int], headroom: int) -> None:
        """DeviceError (a PbgiError) before anything is allocated when the tree's records do
        not fit the device next to one smallest batch of receivers."""
        _refuse_unless_fits(self.rt, self.tree.surfels.shape[0], self.tree.node_count,
                            resident, headroom)

    def _batch_capacity(self, n: int, per_receiver: list[int]) -> int:
        """Receivers per batch for `n` receivers: `batch_size`, less where the device's
        allocation limit or free memory (the tree is on it already) allows fewer."""
        ls = self.local_size
        want = min(self.batch_size, -(-n // ls) * ls)
        fit = self.rt.batch_items(per_receiver, multiple=ls, cap=max(want, ls))
        return min(want, fit)

    def gather(self, position: np.ndarray, normal: np.ndarray, surfel_radiance: np.ndarray, *,
               geometric_normal: np.ndarray | None = None,
               max_solid_angle: float | None = None, max_distance: float | None = None,
               cancel: Callable[[], bool] | None = None,
               progress: Callable[[float], None] | None = None) -> np.ndarray:
        """E / pi at each point (float32 (N, 3)) from surfels of radiance `surfel_radiance`.

        `position`, `normal`: float (N, 3) world space; `geometric_normal`: optional float
        (N, 3), the unit normal of each point's face: light from below that plane is dropped
        (None: the shading normal). `surfel_radiance`: float (S, 3) in surfel order (the tree
        permutes it). `max_solid_angle` overrides the Gatherer's for this gather (a kernel
        argument: smooth bounced light can take coarser clusters). `max_distance`: surfels
        and clusters farther than this are left out (the AO bake's distance; None: all). With
        an `occlusion` Gatherer the result is the unoccluded cosine-weighted fraction of the
        hemisphere instead of light, the same in all three channels. With `counters`,
        `last_counters` holds int32 (N, 6) per point (COUNTER_NAMES), in the points' order.
        """
        rt = self.rt
        n = int(position.shape[0])
        out = np.zeros((n, 3), np.float32)
        if n == 0:
            return out
        t0 = time.perf_counter()
        self.last_fallback = np.zeros(0, np.int64)
        # Bounces gather at the same points: sort them once. The cache keeps the arrays it was
        # computed for alive, so their ids cannot be reused by other arrays meanwhile.
        if self._order_key is None or self._order_key[0] is not position \
                or self._order_key[1] is not normal:
            self._order = receiver_order(position, normal, self.reorder)
            self._order_key = (position, normal)
        order = self._order
        self.last_order_seconds = time.perf_counter() - t0
        # The AO bake draws coverage only: its nodes' power terms stay zero, not summed.
        power = (np.zeros((self.tree.node_count, POWER_FLOATS), np.float32) if self.occlusion
                 else self.tree.node_power(surfel_radiance))
        if self.layout is not None:
            power = power[self.layout.node_order]
        radiance_tree = np.ascontiguousarray(
            np.asarray(surfel_radiance, np.float32)[self.tree.surfel_order])
        radiance_buf = rt.to_device(radiance_tree)
        pos32 = np.asarray(position, np.float32)
        nrm32 = receiver_normals(normal, geometric_normal)
        accept = np.float32(self.max_solid_angle if max_solid_angle is None
                            else max_solid_angle)
        reach = np.float32(np.inf if max_distance is None else max_distance)
        if self.traversal == "chunked_constant":
            return self._gather_constant(position, normal, geometric_normal, pos32, nrm32,
                                         surfel_radiance, order, power, radiance_buf, accept,
                                         reach, cancel, progress)
        power_buf = rt.to_device(power)
        error = np.zeros(1, np.int32)
        error_buf = rt.to_device(error)
        parts = self.last_cube_parts = self.parts_for(n)
        kernel = self.kernel_for(parts)
        # Receivers go up a batch at a time into buffers of `batch` receivers (first = 0).
        batch = self._batch_capacity(n, self._receiver_bytes(parts))
        pos_buf, nrm_buf = rt.empty(batch * 12), rt.empty(batch * 24)
        out_buf = rt.empty(batch * parts * 3 * 4)
        ncounters = len(COUNTER_NAMES)
        counters_buf = rt.empty(batch * parts * ncounters * 4 if self.counters else 4)
        counters = np.zeros((n, ncounters), np.int32) if self.counters else None
        extra = self.chunk_bufs if self.layout is not None else ()
        result = np.empty((n, 3), np.float32)
        # One row per cube part: the parts' light adds up; they count the same nodes.
        part_rows = np.empty((batch, parts, 3), np.float32) if parts > 1 else None
        part_counters = (np.empty((batch, parts, ncounters), np.int32)
                         if parts > 1 and counters is not None else None)
        self.device_bytes = (self.nodes_buf.size + self.surfels_buf.size + power_buf.size
                             + radiance_buf.size + pos_buf.size + nrm_buf.size + out_buf.size
                             + counters_buf.size)
        rt.finish()
        t_kernel = time.perf_counter()
        done = 0
        while done < n:
            raise_if_cancelled(cancel)
            count = min(batch, n - done)
            global_size = -(-(count * parts) // self.local_size) * self.local_size
            rows = order[done:done + count]
            rt.write(pos_buf, np.ascontiguousarray(pos32[rows]))
            rt.write(nrm_buf, np.ascontiguousarray(nrm32[rows]))
            rt.launch(kernel, (global_size,), (self.local_size,), np.int32(0),
                      np.int32(count), pos_buf, nrm_buf, self.nodes_buf, power_buf,
                      self.surfels_buf, radiance_buf, self.weights_buf,
                      accept, np.float32(self.offset), reach, out_buf,
                      counters_buf, error_buf, *extra)
            if part_rows is None:
                rt.read_into(result[done:done + count], out_buf)
            else:
                rt.read_into(part_rows[:count], out_buf)
                np.sum(part_rows[:count], axis=1, out=result[done:done + count])
            if part_counters is not None:
                rt.read_into(part_counters[:count], counters_buf)
                counters[done:done + count] = part_counters[:count, 0]
            elif counters is not None:
                rt.read_into(counters[done:done + count], counters_buf)
            done += count
            if progress is not None:
                progress(done / n)
        rt.read_into(error, error_buf)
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
            self.last_fallback = np.arange(n, dtype=np.int64)
            result = self._fallback.gather(position, normal, surfel_radiance,
                                           geometric_normal=geometric_normal,
                                           max_solid_angle=float(accept),
                                           max_distance=float(reach), cancel=cancel)
            self.last_counters = self._fallback.last_counters
            return result
        out[order] = result
        if counters is not None:
            self.last_counters = np.empty_like(counters)
            self.last_counters[order] = counters
        return out


def surfel_bytes(surfel_count: int, weights_bytes: int) -> dict[str, int]:
    """Device bytes every traversal keeps for the gathers: surfels, their radiance, the pixel
    table."""
    return {"surfels": surfel_count * SURFEL_DTYPE.itemsize, "surfel radiance": surfel_count * 12,
            "pixel weights": weights_bytes}


def tree_bytes(node_count: int) -> dict[str, int]:
    """Device bytes of the node records and their power terms (the stack and chunked_local
    traversals)."""
    return {"nodes": node_count * NODE_DTYPE.itemsize,
            "node power": node_count * 4 * POWER_FLOATS}


def _refuse_unless_fits(rt: Runtime, surfel_count: int, node_count: int,
                        resident: dict[str, int], headroom: int) -> None:
    rt.check_fits(f"The cluster tree ({surfel_count:,} surfels, {node_count:,} nodes)",
                  resident, TOO_BIG_FIX, headroom=headroom)


def check_tree_fits(rt: Runtime, surfel_count: int, res: int) -> None:
    """What a stack-traversal `Gatherer` of the tree over `surfel_count` surfels checks when it
    is made, from the count alone (`kd_node_total`): the light bake asks it before its first
    buffer and builds its tree once, after the rays that find the buried surfels."""
    node_count = kd_node_total(surfel_count, LEAF_SIZE)
    resident = {**surfel_bytes(surfel_count, pixel_table(res).nbytes), **tree_bytes(node_count)}
    headroom = sum(receiver_bytes(MAX_AUTO_PARTS)) * default_local_size("stack", rt.info.is_gpu)
    _refuse_unless_fits(rt, surfel_count, node_count, resident, headroom)


def default_local_size(traversal: str, is_gpu: bool) -> int:
    """Work-items a group, measured fastest (BENCHMARKS.md): on GPUs 128 chunked_local, 64
    otherwise; 8 on CPUs."""
    return (128 if traversal == "chunked_local" else 64) if is_gpu else 8


def receiver_bytes(parts: int = 1, counters: bool = False) -> list[int]:
    """Device bytes per receiver of a batch, per buffer (stack and chunked_local): its
    position, normals, and a result (and counters) row per cube part."""
    return [12, 24, 12 * parts] + ([4 * len(COUNTER_NAMES) * parts] if counters else [])


MAX_AUTO_PARTS = 12
AUTO_PARTS_ITEMS = 40_000
"""On GPUs a gather at n points takes the most cube parts (of 12, 6, 3, 2) that keep n x parts
work-items within AUTO_PARTS_ITEMS. Measured on an H100 (BENCHMARKS.md, issue 11; the rules of
2026-12-23, `OPEN_BEHIND` included): the Cornell box's 1,695 receivers 3.7x faster in 12 parts;
the interior's bounce gathers (20k points, then fewer) 0.97x the time in 2 parts, 1.21x in 6;
its 101k receivers 1.18x in 2. Every part repeats the node tests, which pays only where the
card would otherwise idle (an H200 before those rules: 20k points 1.17x faster in 6)."""


def auto_cube_parts(is_gpu: bool, res: int, n: int) -> int:
    """Work-items per receiver for the stack traversal gathering at `n` points: 1 on CPUs
    (every part walks the whole tree, so parts multiply the node tests: 4x the time in 6 parts
    on PoCL); on GPUs see AUTO_PARTS_ITEMS."""
    if is_gpu:
        for parts in (12, 6, 3, 2):
            if (3 * res) % parts == 0 and n * parts <= AUTO_PARTS_ITEMS:
                return parts
    return 1
