"""The image target's texels on the OpenCL device: rasterization, receivers and margin.

How it works
------------
`rasterize_uv_device` computes what `texels.rasterize_uv` (its numpy twin) computes, texel
for texel: the host places the triangles on the texel grid with the twin's own code
(`texel_boxes`: boxes and float32 edge coefficients; `box_order`: the order the twin tests
them in, whose last covering triangle takes a texel) and uploads them in that order; the
kernels of `kernels/texels.cl` (its header says how) test every texel of every box with the
twin's float32 operations and settle each texel with 32-bit atomics: the highest rank among
the triangles covering its center, else the lowest triangle index among those touching it
that miss its center least. Then they count and compact the texels per segment, so only the
R baked texels come back (texel index, triangle, barycentrics 1 and 2), in ascending texel
order; `finish_bary` (the twin's) makes the barycentrics. The image goes through in bands of
rows whose per-texel buffers fit the device (`Runtime.batch_items`), the boxes in launches of
ITEMS_PER_LAUNCH work-items with `cancel()` asked between them.

`texel_receivers_device` is `texel_receivers` per texel on the device (the per-triangle
normals and altitudes are the twin's, `triangle_frames`), in batches of receivers.
`extend_margin_device` is `extend_margin` ring by ring, one launch per ring, with the image
whole on the device. All three raise DeviceError where the device fails or the data does not
fit. What the bake calls (addon/blender/bake_scene.py, and tests/bench/bench_bake.py the same
way) are `rasterize_uv_on`, `texel_receivers_on` and `extend_margin_on`: the device of a
runtime, and the numpy twins where there is none (`texel_runtime`) or it fails.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .cl_runtime import Runtime, get_runtime
from .errors import DeviceError, raise_if_cancelled
from .receivers import FACE_NORMAL_MIN_SQUARED, GEO_SPLIT_COS
from .scene import Receivers
from .texels import (
    DIVISION_FLOOR,
    NORMAL_MIN_LENGTH,
    OVERLAP_EPS,
    TexelCoverage,
    box_order,
    extend_margin,
    finish_bary,
    rasterize_uv,
    texel_boxes,
    texel_receivers,
    texel_receivers_of,
    texel_triangles,
    triangle_frames,
)

TEXEL_CHUNK = 64        # box columns one work-item tests
TEXEL_SEGMENT = 32      # texels one work-item counts and compacts
ITEMS_PER_LAUNCH = 1 << 18      # work-items per launch on a CPU device: cancel stays responsive
ITEMS_PER_LAUNCH_GPU = 1 << 22  # on a GPU (up to TEXEL_CHUNK texel tests each)
RECEIVERS_PER_LAUNCH = 1 << 22  # texel receivers per batch (at most)
LOCAL_SIZE = 64         # work-items per group: a multiple of a GPU warp
TEXEL_NONE = -1         # no triangle covers the texel's center (owner buffer's fill)
BORDER_NONE = 2**31 - 1  # no triangle touches the texel (border buffer's fill)
SCORE_NONE = -(2**31)   # no touch score yet (best buffer's fill)
MARGIN_UNFILLED = 2**31 - 1  # margin level of a texel not filled yet
MAX_BOX = 1 << 24       # box sides from here on: float32 misses columns; the twin does those
MAX_BAND_TEXELS = 2**31 - 1  # band-relative texel indices are 32-bit
TOO_BIG_FIX = "Lower Image Size (Output), or use a device with more memory."


def kernel_defines(rt: Runtime) -> dict[str, object]:
    """The -D options of kernels/texels.cl (every constant it uses has its home here or in
    texels.py / receivers.py). Sums and the geometric-normal test run in double where the
    device has it, as the twins do in float64."""
    double = "cl_khr_fp64" in (rt.device.extensions or "")
    return {
        "TEXEL_CHUNK": TEXEL_CHUNK,
        "TEXEL_SEGMENT": TEXEL_SEGMENT,
        "OVERLAP_EPS": OVERLAP_EPS,
        "TEXEL_NONE": TEXEL_NONE,
        "BORDER_NONE": BORDER_NONE,
        "SCORE_NONE": f"({SCORE_NONE + 1}-1)",  # INT_MIN is no literal in C
        "MARGIN_UNFILLED": MARGIN_UNFILLED,
        "NORMAL_MIN_LENGTH": NORMAL_MIN_LENGTH,
        "DIVISION_FLOOR": DIVISION_FLOOR,
        "GEO_SPLIT_COS": repr(GEO_SPLIT_COS) + ("" if double else "f"),
        "FACE_NORMAL_MIN_SQUARED": FACE_NORMAL_MIN_SQUARED,
        "TEXEL_DOUBLE": int(double),
    }


def _groups(count: int) -> tuple[tuple[int], tuple[int]]:
    """Global and local size for `count` work-items (kernels skip the ones past the end)."""
    return (max(-(-count // LOCAL_SIZE), 1) * LOCAL_SIZE,), (LOCAL_SIZE,)


def _fill(rt: Runtime, buffer, value: int, count: int) -> None:
    rt.fill(buffer, np.array([value], np.int32), 4 * count)


def _join(parts: list[np.ndarray]) -> np.ndarray:
    """The bands' parts as one array (no copy for one band)."""
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _coverage(size: int, texel, code, b12, overlap: int, boxes) -> TexelCoverage:
    """The TexelCoverage of the compacted device output (code: triangle, or -1 - triangle
    for texels only touched)."""
    code = np.asarray(code, np.int32)
    inside = code >= 0
    tri = code.astype(np.int64)
    touched = np.flatnonzero(~inside)
    tri[touched] = -1 - tri[touched]
    return TexelCoverage(size, np.asarray(texel, np.int64), tri,
                         finish_bary(np.asarray(b12, np.float32).reshape(-1, 2), inside),
                         inside, overlap, boxes.degenerate, boxes.wrapped)


def rasterize_uv_device(rt: Runtime, uv, size: int,
                        cancel: Callable[[], bool] | None = None) -> TexelCoverage:
    """`texels.rasterize_uv` on `rt`'s device: the same TexelCoverage (UVTooLarge and
    ValueError the same way). `cancel()` is asked between launches (BakeCancelled)."""
    boxes = texel_boxes(uv, size)
    order = box_order(boxes.nx, boxes.ny)
    if order.size == 0:
        return _coverage(size, [], [], np.zeros((0, 2), np.float32), 0, boxes)
    nx, ny = boxes.nx[order], boxes.ny[order]
    if max(int(nx.max()), int(ny.max())) >= MAX_BOX:
        return rasterize_uv(uv, size, cancel)
    box = np.column_stack([np.mod(boxes.lo[order], size), nx, ny]).astype(np.int32)
    items = ny * -(-nx // TEXEL_CHUNK)  # work-items per triangle: rows x chunks
    start = np.concatenate([[0], np.cumsum(items)]).astype(np.uint64)
    total = int(start[-1])
    rank_of = np.full(boxes.nx.shape[0], -1, np.int32)
    rank_of[order] = np.arange(order.size, dtype=np.int32)
    resident = {"start": start, "box": box, "coef": boxes.coef[order].reshape(-1, 12),
                "triangle_of_rank": order.astype(np.int32), "rank_of_triangle": rank_of}
    # Per band row: owner, strict, best, border; the outputs at worst (every texel baked);
    # count, extra and offset per segment.
    segment_row = 4 * (-(-size // TEXEL_SEGMENT) + 1)
    per_row = [4 * size] * 6 + [8 * size] + [segment_row] * 3
    rt.check_fits(f"The UV triangles ({order.size:,} with texels)",
                  {k: v.nbytes for k, v in resident.items()}, TOO_BIG_FIX,
                  headroom=sum(per_row))
    kernels = {name: rt.kernel("texels.cl", name, kernel_defines(rt))
               for name in ("texel_cover", "texel_border", "texel_count", "texel_compact")}
    d = {k: rt.to_device(v) for k, v in resident.items()}
    band_rows = rt.batch_items(per_row, cap=min(size, MAX_BAND_TEXELS // size))
    scratch = [rt.empty(4 * band_rows * size) for _ in range(4)]
    scratch += [rt.empty(4 * -(-band_rows * size // TEXEL_SEGMENT)) for _ in range(3)]
    parts = [_band(rt, kernels, d, scratch, order.size, total, size, band_lo,
                   min(band_rows, size - band_lo), cancel)
             for band_lo in range(0, size, band_rows)]
    found = [part for part in parts if part[0].size]
    if not found:
        return _coverage(size, [], [], np.zeros((0, 2), np.float32),
                         sum(part[3] for part in parts), boxes)
    return _coverage(size, *(_join([part[k] for part in found]) for k in range(3)),
                     sum(part[3] for part in parts), boxes)


def _band(rt: Runtime, kernels: dict, d: dict, scratch: list, ranks: int, total: int,
          size: int, band_lo: int, rows: int, cancel: Callable[[], bool] | None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Rows band_lo .. band_lo + rows of the image (see kernels/texels.cl): the baked texels'
    indices (int64), triangle codes (int32: -1 - triangle where only touched), barycentrics
    1 and 2 (float32 (n, 2)), and the band's overlap count. `d`: the triangles' buffers;
    `scratch`: owner, strict, best, border per texel, count, extra, offset per segment."""
    d_owner, d_strict, d_best, d_border, d_count, d_extra, d_offset = scratch
    texels = rows * size
    _fill(rt, d_owner, TEXEL_NONE, texels)
    _fill(rt, d_strict, 0, texels)
    _fill(rt, d_best, SCORE_NONE, texels)
    _fill(rt, d_border, BORDER_NONE, texels)
    band = (np.int32(size), np.int32(band_lo), np.int32(rows))
    per_launch = ITEMS_PER_LAUNCH_GPU if rt.info.is_gpu else ITEMS_PER_LAUNCH
    for name, args in (("texel_cover", (d["box"], d["coef"], *band, d_owner, d_strict,
                                        d_best)),
                       ("texel_border", (d["box"], d["coef"], d["triangle_of_rank"], *band,
                                         d_owner, d_best, d_border))):
        for first in range(0, total, per_launch):
            raise_if_cancelled(cancel)
            end = min(first + per_launch, total)
            rt.launch(kernels[name], *_groups(end - first), d["start"], np.uint32(ranks),
                      np.uint64(first), np.uint64(end), *args)
            rt.finish()  # one launch at a time: cancel() is asked between them
    n_seg = -(-texels // TEXEL_SEGMENT)
    rt.launch(kernels["texel_count"], *_groups(n_seg), np.uint32(texels), d_owner, d_border,
              d_strict, d_count, d_extra)
    counts = rt.read(d_count, np.uint32, (n_seg,))
    overlap = int(rt.read(d_extra, np.uint32, (n_seg,)).sum(dtype=np.int64))
    found = int(counts.sum(dtype=np.int64))
    if found == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, 2), np.float32), \
            overlap
    rt.write(d_offset, np.concatenate([[0], np.cumsum(counts[:-1])]).astype(np.uint32))
    d_texel, d_code, d_bary = rt.empty(4 * found), rt.empty(4 * found), rt.empty(8 * found)
    rt.launch(kernels["texel_compact"], *_groups(n_seg), np.uint32(texels), d_offset, d_owner,
              d_border, d_best, d["box"], d["coef"], d["triangle_of_rank"],
              d["rank_of_triangle"], np.int32(size), np.int32(band_lo), d_texel, d_code,
              d_bary)
    texel = np.add(rt.read(d_texel, np.uint32, (found,)), np.int64(band_lo * size),
                   dtype=np.int64)
    return (texel, rt.read(d_code, np.int32, (found,)),
            rt.read(d_bary, np.float32, (found, 2)), overlap)


def texel_receivers_device(rt: Runtime, coverage: TexelCoverage, triangle_position,
                           triangle_normal, albedo=None, min_edge_distance: float = 0.0,
                           cancel: Callable[[], bool] | None = None) -> Receivers:
    """`texels.texel_receivers` on `rt`'s device (the same receivers within float32
    rounding). `cancel()` is asked between batches (BakeCancelled)."""
    tp, tn = texel_triangles(coverage, triangle_position, triangle_normal)
    count = coverage.count
    geometric, altitude = triangle_frames(tp)
    position = np.empty((count, 3), np.float32)
    normal = np.empty((count, 3), np.float32)
    bound = np.empty((count, 3), np.float32)
    if count:
        resident = {"corners": tp, "corner normals": tn, "face normals": geometric,
                    "altitudes": altitude}
        per_receiver = [4, 12, 12, 12, 12]  # triangle, barycentrics, the three outputs
        rt.check_fits(f"The texels' triangles ({tp.shape[0]:,})",
                      {k: v.nbytes for k, v in resident.items()}, TOO_BIG_FIX,
                      headroom=LOCAL_SIZE * sum(per_receiver))
        kernel = rt.kernel("texels.cl", "texel_receivers", kernel_defines(rt))
        d = [rt.to_device(np.ascontiguousarray(v)) for v in resident.values()]
        batch = rt.batch_items(per_receiver, reserved=0, multiple=LOCAL_SIZE,
                               cap=max(min(count, RECEIVERS_PER_LAUNCH), LOCAL_SIZE))
        d_tri, d_bary, d_pos, d_nrm, d_bound = (rt.empty(batch * b) for b in per_receiver)
        for lo in range(0, count, batch):
            raise_if_cancelled(cancel)
            hi = min(lo + batch, count)
            rt.write(d_tri, coverage.triangle[lo:hi].astype(np.int32))
            rt.write(d_bary, coverage.bary[lo:hi].astype(np.float32))
            rt.launch(kernel, *_groups(hi - lo), np.uint32(hi - lo), d_tri, d_bary, *d,
                      np.float32(min_edge_distance), d_pos, d_nrm, d_bound)
            rt.read_into(position[lo:hi], d_pos)
            rt.read_into(normal[lo:hi], d_nrm)
            rt.read_into(bound[lo:hi], d_bound)
    return texel_receivers_of(position, normal, bound, albedo)


def extend_margin_device(rt: Runtime, values, filled, margin: int) -> np.ndarray:
    """`texels.extend_margin` on `rt`'s device (the same values; exactly where the device
    has doubles). float32, the shape of `values` ((H, W) or (H, W, C))."""
    values = np.array(values, np.float32, copy=True)
    h, w = values.shape[:2]
    channels = values.shape[2] if values.ndim == 3 else 1
    done = np.array(filled, bool).reshape(h * w)
    if margin <= 0 or not done.any() or done.all():
        return values
    level = np.where(done, 0, MARGIN_UNFILLED).astype(np.int32)
    rt.check_fits(f"The {w} x {h} image's margin", {"values": values.nbytes,
                                                    "levels": level.nbytes}, TOO_BIG_FIX)
    kernel = rt.kernel("texels.cl", "margin_ring", kernel_defines(rt))
    flat = values.reshape(h * w * channels)
    d_values, d_level, d_changed = rt.empty(flat.nbytes), rt.empty(level.nbytes), \
        rt.empty(4)
    rt.write(d_values, flat)
    rt.write(d_level, level)
    changed = np.zeros(1, np.int32)
    for ring in range(1, int(margin) + 1):
        _fill(rt, d_changed, 0, 1)
        rt.launch(kernel, *_groups(h * w), np.int32(h), np.int32(w), np.int32(channels),
                  np.int32(ring), d_values, d_level, d_changed)
        if not rt.read_into(changed, d_changed)[0]:
            break  # the image is full, or nothing is left within reach
    rt.read_into(flat, d_values)
    return values


# The image target's entry points: the device where there is one, else (or where it fails)
# the numpy twins. The add-on's bake (addon/blender/bake_scene.py) and the benchmarks call these.
def texel_runtime(device: str | None) -> Runtime | None:
    """The shared runtime of `device` (an id or name part; None / "AUTO": the best device),
    or None where no OpenCL device opens (the twins then do the work)."""
    try:
        return get_runtime(device)
    except DeviceError:
        return None


def _on_device(rt: Runtime | None, device: Callable[[], object], twin: Callable[[], object]):
    """`device()` where `rt` is a runtime and it succeeds, else `twin()` (numpy)."""
    if rt is not None:
        try:
            return device()
        except DeviceError:
            pass
    return twin()


def rasterize_uv_on(rt: Runtime | None, uv, size: int,
                    cancel: Callable[[], bool] | None = None) -> TexelCoverage:
    """`rasterize_uv_device` on `rt`; `rasterize_uv` where `rt` is None or its device fails."""
    return _on_device(rt, lambda: rasterize_uv_device(rt, uv, size, cancel),
                      lambda: rasterize_uv(uv, size, cancel))


def texel_receivers_on(rt: Runtime | None, coverage: TexelCoverage, triangle_position,
                       triangle_normal, albedo=None, min_edge_distance: float = 0.0,
                       cancel: Callable[[], bool] | None = None) -> Receivers:
    """`texel_receivers_device` on `rt`; `texel_receivers` where `rt` is None or fails."""

    def twin() -> Receivers:
        raise_if_cancelled(cancel)
        return texel_receivers(coverage, triangle_position, triangle_normal, albedo,
                               min_edge_distance)

    return _on_device(rt, lambda: texel_receivers_device(
        rt, coverage, triangle_position, triangle_normal, albedo, min_edge_distance, cancel),
        twin)


def extend_margin_on(rt: Runtime | None, values, filled, margin: int) -> np.ndarray:
    """`extend_margin_device` on `rt`; `extend_margin` where `rt` is None or fails."""
    return _on_device(rt, lambda: extend_margin_device(rt, values, filled, margin),
                      lambda: extend_margin(values, filled, margin))
