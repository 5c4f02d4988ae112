"""The paper's `__constant` chunks: the host side of `Gatherer(traversal="chunked_constant")`.

How it works
------------
The tree's chunks are sorted into waves (a chunk comes after the chunks that defer nodes to
it); each chunk's nodes, and per gather its power, are padded to an aligned block bound as a
`__constant` sub-buffer for one launch. A batch of receivers keeps its raster cubes, deferred
node queues and counters in global memory between launches: `constant_init`, then one
`gather_chunked_constant` launch per chunk some receiver of the batch needs, wave by wave,
then `constant_finish`. Receivers whose queue overflowed are gathered again with the stack
traversal. `Gatherer` (gather.py) mixes this in; the attributes it uses are the Gatherer's.
"""

from __future__ import annotations

import time

import numpy as np

from .chunks import chunk_layout, wave_layout
from .errors import DeviceError, raise_if_cancelled
from .raster_cube import raster_cube_bytes
from .records import (
    COUNTER_NAMES,
    NODE_DTYPE,
    POWER_FLOATS,
    UNION_BITS,
)
from .records import GATHER_ERROR_PENDING_OVERFLOW as ERROR_PENDING_OVERFLOW
from .records import GATHER_ERROR_STACK_OVERFLOW as ERROR_STACK_OVERFLOW

INT_MAX = 2**31 - 1


class ConstantChunks:
    """The chunked_constant traversal's methods of `Gatherer`."""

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
        cube_bytes = raster_cube_bytes(self.res, self.cube_half, occlusion=self.occlusion)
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
        rt.finish()
        t_kernel = time.perf_counter()
        done = 0
        while done < n:
            raise_if_cancelled(cancel)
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
                self._fallback = type(self)(self.rt, self.tree, traversal="stack",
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
