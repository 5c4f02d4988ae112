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
see progress between them. A batch's positions and normals are uploaded, and its results read
back, batch by batch, into buffers sized from the device (`Runtime.batch_items`): any number of
receivers fits. The tree, its surfels and their power stay whole on the device (every receiver
may visit any node); `Gatherer` refuses, before allocating, a tree that does not fit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .chunks import chunk_layout, wave_layout
from .cl_runtime import Runtime, cl
from .cluster_tree import ClusterTree
from .errors import BakeCancelled, DeviceError
from .records import NODE_DTYPE
from .reorder import METHODS, receiver_order
from .settings import TRAVERSALS

ERROR_STACK_OVERFLOW = 1
ERROR_PENDING_OVERFLOW = 2
POWER_FLOATS = 36  # per node: 3 channels x (9 SH coefficients + power vector), records.h
INT_MAX = 2**31 - 1
GEO_SAME_COS = 0.99999  # raster.h: a geometric normal this close to the shading one: no mask
BATCH_CAP = 1 << 18  # receivers per launch at most: cancel and progress stay responsive
TOO_BIG_FIX = ("Lower the surfel budget (Quality > Surfel Budget, BakeSettings.surfel_budget) "
               "or use a device with more memory.")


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


def pixel_directions(res: int) -> np.ndarray:
    """Unit direction of each raster-cube pixel's center in the receiver's local frame
    (x along T, y along B, z along N), float64 (3 res^2, 3)."""
    face, a0, a1, b0, b1 = pixel_bounds(res)
    a, b = 0.5 * (a0 + a1), 0.5 * (b0 + b1)
    one = np.ones_like(a)
    d = np.select([face[:, None] == k for k in range(5)],
                  [np.column_stack(c) for c in ((a, b, one), (one, a, b), (-one, a, b),
                                                (a, one, b), (a, -one, b))])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def pixel_table(res: int) -> np.ndarray:
    """What the kernels read as `pixel_weight`: the cosine-weighted solid angles, the solid
    angles, then the center directions (x, y, z per pixel). float32 (5 * 3 res^2,)."""
    return np.concatenate([pixel_weights(res), pixel_solid_angles(res),
                           pixel_directions(res).ravel()]).astype(np.float32)


def receiver_normals(normal: np.ndarray, geometric_normal: np.ndarray | None) -> np.ndarray:
    """The kernels' `receiver_normal` rows: shading normal, then geometric normal (the shading
    normal again when None), per receiver. float32 (N, 6)."""
    n = np.asarray(normal, np.float32).reshape(-1, 3)
    g = n if geometric_normal is None else np.asarray(geometric_normal, np.float32)
    return np.ascontiguousarray(np.concatenate([n, g.reshape(-1, 3)], axis=1))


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


CUBE_DEPTHS_PER_PIXEL = 3
CUBE_VALUES_PER_PIXEL = 8
"""Per pixel of kernels/raster.h's raster_cube: 3 float depths (front range, back nearest) and
8 values (front and back coverage and RGB), floats or, with `cube_half`, half floats."""


def raster_cube_bytes(res: int, half: bool = False) -> int:
    """sizeof(raster_cube) for raster resolution `res` (3 res^2 pixels): the __constant
    traversal keeps the cubes in global memory (checked against the C struct in tests)."""
    return 3 * res * res * (4 * CUBE_DEPTHS_PER_PIXEL + (2 if half else 4) * CUBE_VALUES_PER_PIXEL)


class Gatherer:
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
                 occlusion: bool = False, cube_half: bool = False):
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
        if pending_size is None:
            pending_size = 1024 if traversal == "chunked_constant" else 384
        self.pending_size = int(pending_size)
        # Work-group sizes measured fastest (BENCHMARKS.md): 128 chunked / 64 stack on GPUs.
        gpu_local = 128 if traversal == "chunked_local" else 64
        self.local_size = int(local_size or (gpu_local if rt.info.is_gpu else 8))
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
                   "GEO_SAME_COS": f"{GEO_SAME_COS}f",
                   "PBGI_COUNTERS": int(self.counters)}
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
            resident.update(nodes=nodes.nbytes, **{"node power": nodes.shape[0] * 4 * POWER_FLOATS})
            if self.layout is not None:
                resident.update(**{"chunk map": self.layout.node_chunk.nbytes,
                                   "chunk ranges": self.layout.chunk_begin.nbytes})
            self._check_fits(resident, sum(self._receiver_bytes()) * self.local_size)
            if self.layout is not None:
                self.chunk_bufs = (rt.to_device(self.layout.node_chunk),
                                   rt.to_device(self.layout.chunk_begin))
        name = {"stack": "gather", "chunked_local": "gather_chunked_local",
                "chunked_constant": "gather_chunked_constant"}[traversal]
        self.kernel = rt.kernel("gather.cl", name, defines)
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
                             counters=counters, occlusion=occlusion, cube_half=cube_half)

    def _resident_bytes(self, weights_bytes: int) -> dict[str, int]:
        """Bytes of what stays on the device for every gather, common to all traversals."""
        surfels = self.tree.surfels
        return {"surfels": surfels.nbytes, "surfel radiance": surfels.shape[0] * 12,
                "pixel weights": weights_bytes}

    def _receiver_bytes(self) -> list[int]:
        """Device bytes per receiver of a batch, per buffer (stack and chunked_local)."""
        return [12, 24, 12] + ([4 * len(COUNTER_NAMES)] if self.counters else [])

    def _check_fits(self, resident: dict[str, int], headroom: int) -> None:
        """DeviceError (a PbgiError) before anything is allocated when the tree's records do
        not fit the device next to one smallest batch of receivers."""
        self.rt.check_fits(f"The cluster tree ({self.tree.surfels.shape[0]:,} surfels, "
                           f"{self.tree.node_count:,} nodes)", resident, TOO_BIG_FIX,
                           headroom=headroom)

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
        power = self.tree.node_power(surfel_radiance)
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
        # Receivers go up a batch at a time into buffers of `batch` receivers (first = 0).
        batch = self._batch_capacity(n, self._receiver_bytes())
        pos_buf, nrm_buf = rt.empty(batch * 12), rt.empty(batch * 24)
        out_buf = rt.empty(batch * 3 * 4)
        ncounters = len(COUNTER_NAMES)
        counters_buf = rt.empty(batch * ncounters * 4 if self.counters else 4)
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
            count = min(batch, n - done)
            global_size = -(-count // self.local_size) * self.local_size
            try:
                rows = order[done:done + count]
                rt.write(pos_buf, np.ascontiguousarray(pos32[rows]))
                rt.write(nrm_buf, np.ascontiguousarray(nrm32[rows]))
                rt.launch(self.kernel, (global_size,), (self.local_size,), np.int32(0),
                          np.int32(count), pos_buf, nrm_buf, self.nodes_buf, power_buf,
                          self.surfels_buf, radiance_buf, self.weights_buf,
                          accept, np.float32(self.offset), reach, out_buf,
                          counters_buf, error_buf, *extra)
                rt.read_into(result[done:done + count], out_buf)
                if counters is not None:
                    rt.read_into(counters[done:done + count], counters_buf)
            except cl.Error as exc:
                raise DeviceError(f"Gather kernel failed on {rt.info.label}: {exc}") from exc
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

    # The paper's __constant chunks ---------------------------------------------------------
    def _init_constant(self, defines: dict, chunk_size: int, batch_size: int | None,
                       resident: dict[str, int]) -> None:
        """Chunks sorted into waves, each chunk's nodes (and, per gather, power) padded to an
        aligned block that is bound as a `__constant` sub-buffer; batch size from memory.
        `resident`: the other bytes that stay on the device (checked here with the blocks)."""
        rt, tree = self.rt, self.tree
        self.layout, self.wave_begin = wave_layout(
            chunk_layout(tree.nodes, tree.topology.node_level, chunk_size))
        layout = self.layout
        dev = rt.device
        align = max(1, int(dev.mem_base_addr_align) // 8)  # bytes
        cmax = max(1, layout.max_chunk_nodes)

        def slots(itemsize: int) -> int:  # records per chunk block: a multiple of the alignment
            step = align // np.gcd(align, itemsize)
            return -(-cmax // step) * step

        self._node_slots, self._power_slots = slots(NODE_DTYPE.itemsize), slots(4 * POWER_FLOATS)
        limit = int(dev.max_constant_buffer_size)
        for what, nbytes in (("node", self._node_slots * NODE_DTYPE.itemsize),
                             ("power", self._power_slots * 4 * POWER_FLOATS)):
            if nbytes > limit:
                raise ValueError(f"chunk_size: a chunk's {what} records ({nbytes} bytes) exceed "
                                 f"the {limit}-byte constant buffers of {rt.info.label}")
        chunks = layout.chunk_count
        # Per receiver between launches: raster cube, queue, its length and next chunk, the
        # result, counters, and its position and normal. A batch fits max_mem_alloc_size per
        # buffer and a share of the device's memory (Runtime.memory_budget: half on GPUs; an
        # eighth on CPUs, whose memory is the host's) next to the resident records.
        cube_bytes = raster_cube_bytes(self.res, self.cube_half)
        ls = self.local_size
        per_receiver = [cube_bytes, 4 * self.pending_size, 4, 4, 12, 12, 24]
        if self.counters:
            per_receiver += [4 * (len(COUNTER_NAMES) + 1), 4 * len(COUNTER_NAMES),
                             -(-(UNION_BITS // 8) // ls)]
        resident.update(**{"chunk node blocks": chunks * self._node_slots * NODE_DTYPE.itemsize,
                           "chunk power blocks": chunks * self._power_slots * 4 * POWER_FLOATS,
                           "chunk map": layout.node_chunk.nbytes, "chunk ranges": chunks * 8})
        self._check_fits(resident, sum(per_receiver) * ls)
        fit = rt.batch_items(per_receiver, reserved=sum(resident.values()), multiple=ls)
        local = np.arange(layout.nodes.shape[0]) - layout.chunk_begin[layout.node_chunk]
        self._node_slot = layout.node_chunk.astype(np.int64) * self._node_slots + local
        self._power_slot = layout.node_chunk.astype(np.int64) * self._power_slots + local
        padded = np.zeros(chunks * self._node_slots, NODE_DTYPE)
        padded[self._node_slot] = layout.nodes
        self.const_nodes_buf = rt.to_device(padded)
        self.const_power_buf = rt.empty(chunks * self._power_slots * 4 * POWER_FLOATS)
        nb, pb = self._node_slots * NODE_DTYPE.itemsize, self._power_slots * 4 * POWER_FLOATS
        self._node_subs = [self.const_nodes_buf.get_sub_region(c * nb, nb) for c in range(chunks)]
        self._power_subs = [self.const_power_buf.get_sub_region(c * pb, pb)
                            for c in range(chunks)]
        self.node_chunk_buf = rt.to_device(layout.node_chunk)
        self.chunk_range_buf = rt.empty(chunks * 8)
        # Receiver state coalesced across a work-group on GPUs, contiguous per receiver on CPUs.
        self._interleaved = bool(rt.info.is_gpu)
        defines.update(CONSTANT_CHUNKS=1, PENDING_SIZE=self.pending_size,
                       STATE_INTERLEAVED=int(self._interleaved), RASTER_SPACE="__global")
        kernel_defines = dict(defines)
        self._init_kernel = rt.kernel("gather.cl", "constant_init", kernel_defines)
        self._finish_kernel = rt.kernel("gather.cl", "constant_finish", kernel_defines)
        self.batch_size = min(int(batch_size), fit) if batch_size else fit
        self._cube_bytes = cube_bytes
        self._state: dict | None = None
        self._state_capacity = 0

    def _constant_state(self, n: int) -> dict:
        """Per-receiver buffers for batches of min(n, batch_size) receivers (kept, grown)."""
        cap = min(self.batch_size, -(-n // self.local_size) * self.local_size)
        if self._state is None or self._state_capacity < cap:
            rt = self.rt
            self._state = None  # freed before the larger one is allocated
            groups = -(-cap // self.local_size)
            self._state = dict(
                cube=rt.empty(cap * self._cube_bytes), queue=rt.empty(cap * 4 * self.pending_size),
                qlen=rt.empty(cap * 4), next=rt.empty(cap * 4), out=rt.empty(cap * 12),
                counters_state=rt.empty(cap * 4 * (len(COUNTER_NAMES) + 1) if self.counters
                                        else 4),
                counters_out=rt.empty(cap * 4 * len(COUNTER_NAMES) if self.counters else 4),
                union=rt.empty(groups * (UNION_BITS // 8) if self.counters else 4),
                pos=rt.empty(cap * 12), nrm=rt.empty(cap * 24))
            self._state_capacity = cap
        return self._state

    def _gather_constant(self, position, normal, geometric_normal, pos32, nrm32,
                         surfel_radiance, order, power, radiance_buf, accept, reach, cancel,
                         progress) -> np.ndarray:
        """Batches of receivers, each swept over the chunks it needs, one launch per chunk;
        each batch's positions and normals go up into the state's `pos` / `nrm` buffers."""
        rt = self.rt
        n = int(position.shape[0])
        padded = np.zeros((self.layout.chunk_count * self._power_slots, POWER_FLOATS),
                          np.float32)
        padded[self._power_slot] = power.reshape(power.shape[0], -1)
        rt.write(self.const_power_buf, padded)
        st = self._constant_state(n)
        stride = self._state_capacity
        error = np.zeros(1, np.int32)
        error_buf = rt.to_device(error)
        ncounters = len(COUNTER_NAMES)
        counters = np.zeros((n, ncounters), np.int32) if self.counters else None
        result = np.empty((n, 3), np.float32)
        self.device_bytes = (self.const_nodes_buf.size + self.const_power_buf.size
                             + self.surfels_buf.size + radiance_buf.size
                             + sum(b.size for b in st.values()))
        ls = self.local_size
        k = self.kernel
        k.set_args(np.int32(0), np.int32(0), np.int32(0), np.int32(stride), st["pos"], st["nrm"],
                   self._node_subs[0], self._power_subs[0], np.int32(0), np.int32(0),
                   np.int32(0), self.node_chunk_buf, self.surfels_buf, radiance_buf,
                   self.weights_buf, accept, np.float32(self.offset), reach,
                   st["cube"], st["queue"], st["qlen"], st["next"], self.chunk_range_buf,
                   st["counters_state"], st["union"], np.int32(ls), error_buf)
        begin = self.layout.chunk_begin
        waves = self.wave_begin
        empty_range = np.array([INT_MAX, -1], np.int32)
        overflowed: list[np.ndarray] = []
        launches = loads = 0
        rt.queue.finish()
        t_kernel = time.perf_counter()
        done = 0
        try:
            while done < n:
                if cancel is not None and cancel():
                    raise BakeCancelled("Bake cancelled")
                count = min(stride, n - done)
                rounded = -(-count // ls) * ls
                rows = order[done:done + count]
                rt.write(st["pos"], np.ascontiguousarray(pos32[rows]))
                rt.write(st["nrm"], np.ascontiguousarray(nrm32[rows]))
                rt.launch(self._init_kernel, (rounded,), (ls,), np.int32(count), np.int32(stride),
                          st["cube"], st["queue"], st["qlen"], st["next"], st["counters_state"])
                rt.fill(self.chunk_range_buf, empty_range)
                rt.write(self.chunk_range_buf, np.array([0, count - 1], np.int32))
                if self.counters:
                    rt.fill(st["union"], np.zeros(1, np.uint32))
                k.set_arg(1, np.int32(count))
                for w in range(len(waves) - 1):
                    cb, ce = int(waves[w]), int(waves[w + 1])
                    ranges = np.empty((ce - cb, 2), np.int32)
                    # Blocks until the earlier waves are done: their deferrals are all in.
                    rt.read_into(ranges, self.chunk_range_buf, src_offset=8 * cb)
                    for j in np.flatnonzero(ranges[:, 0] <= ranges[:, 1]):
                        c = cb + int(j)
                        lo = int(ranges[j, 0]) // ls * ls
                        size = -(-(int(ranges[j, 1]) + 1 - lo) // ls) * ls
                        k.set_arg(2, np.int32(lo))
                        k.set_arg(6, self._node_subs[c])
                        k.set_arg(7, self._power_subs[c])
                        k.set_arg(8, np.int32(c))
                        k.set_arg(9, np.int32(begin[c]))
                        k.set_arg(10, np.int32(begin[c + 1] - begin[c]))
                        rt.launch(k, (size,), (ls,), set_args=False)
                        launches += 1
                rt.launch(self._finish_kernel, (rounded,), (ls,), np.int32(count),
                          np.int32(stride), st["cube"], st["pos"], st["nrm"], self.weights_buf,
                          st["out"], st["counters_state"], st["counters_out"])
                rt.read_into(result[done:done + count], st["out"])
                if counters is not None:
                    rt.read_into(counters[done:done + count], st["counters_out"])
                    self._group_union(counters[done:done + count], st, count)
                    state = np.empty(stride * (ncounters + 1), np.int32)
                    rt.read_into(state, st["counters_state"])
                    state = (state.reshape(ncounters + 1, stride) if self._interleaved
                             else state.reshape(stride, ncounters + 1).T)
                    loads += int(state[ncounters, :count].sum())
                rt.read_into(error, error_buf)
                if error[0] & ERROR_PENDING_OVERFLOW:
                    qlen = np.empty(count, np.int32)
                    rt.read_into(qlen, st["qlen"])
                    overflowed.append(done + np.flatnonzero(qlen < 0))
                done += count
                if progress is not None:
                    progress(done / n)
        except cl.Error as exc:
            raise DeviceError(f"Gather kernel failed on {rt.info.label}: {exc}") from exc
        self.last_kernel_seconds = time.perf_counter() - t_kernel
        self.last_launches, self.last_draw_chunks = launches, loads
        if error[0] & ERROR_STACK_OVERFLOW:
            raise DeviceError(f"Gather traversal stack overflowed ({self.stack_size} entries)")
        redo = np.concatenate(overflowed) if overflowed else np.zeros(0, np.int64)
        if redo.size:
            if not self.fallback_to_stack:
                raise DeviceError("Chunked gather: a receiver's pending list overflowed; use "
                                  "the stack traversal or a larger pending_size")
            # Those receivers alone are gathered again with the stack traversal (same light).
            if self._fallback is None:
                self._fallback = Gatherer(self.rt, self.tree, traversal="stack",
                                          **self._options)
            pts = order[redo]
            self.last_fallback = np.sort(pts).astype(np.int64)
            result[redo] = self._fallback.gather(
                position[pts], normal[pts], surfel_radiance, cancel=cancel,
                max_solid_angle=float(accept), max_distance=float(reach),
                geometric_normal=None if geometric_normal is None else geometric_normal[pts])
            if counters is not None:
                counters[redo] = self._fallback.last_counters
        out = np.empty((n, 3), np.float32)
        out[order] = result
        if counters is not None:
            self.last_counters = np.empty_like(counters)
            self.last_counters[order] = counters
        return out

    def _group_union(self, counters: np.ndarray, st: dict, count: int) -> None:
        """Column 5: set bits of each work-group's visited-node map, read from the device."""
        groups = -(-count // self.local_size)
        bits = np.empty((groups, UNION_BITS // 32), np.uint32)
        self.rt.read_into(bits, st["union"])
        ones = np.unpackbits(bits.view(np.uint8), axis=1).sum(axis=1)
        counters[:, 5] = ones[np.arange(count) // self.local_size]
