"""Shading points for the image target: one receiver per covered texel, and the margin.

How it works
------------
`rasterize_uv` finds, for every texel of a `size` x `size` image, the UV triangle it belongs
to and the barycentric coordinates of its center, fully vectorized: triangles are processed in
batches; each contributes the texels of its bounding box, which are tested with the three edge
functions at the texel center (covered) and, with each edge pushed out by half a texel's extent
along its normal, against the whole texel square (touched: conservative rasterization). A texel
whose center a triangle covers takes that triangle; a texel only touched (island borders, thin
slivers) takes the touching triangle whose center test fails least, at the point of the
triangle nearest its center (so bilinear filtering never reads an unbaked, dark texel at a
border). Texel centers strictly inside two triangles are UV overlaps, counted for a warning.
UVs outside 0..1 wrap (REPEAT): each triangle is shifted by whole tiles so its centroid lies in
the unit square, and texel indices wrap modulo the size.

`texel_receivers` turns the texels into `Receivers` by interpolating world positions and
corner normals (smooth or flat, as the mesh says) with those barycentrics. `extend_margin`
grows the baked values outward from the covered texels, ring by ring (each new texel takes the
mean of its already filled 8-neighbors, Cycles' "Extend" margin), touching no covered texel.
Images are stored with rows bottom-up (row y: v = (y + 0.5) / size), Blender's layout.

These three are the numpy twins of texels_device.py, which does the same on the OpenCL device
(kernels/texels.cl) from the same `texel_boxes` and `box_order`; the bake uses the device and
falls back to these.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import raise_if_cancelled
from .receivers import geometric_normals
from .scene import Receivers
from .validate import as_array as _as

BATCH_CANDIDATES = 4_000_000  # texel tests per vectorized batch (about 300 MB of temporaries)
OVERLAP_EPS = 1e-4            # barycentric margin for "strictly inside" (overlap detection)
BORDER_INSET = 0.01           # touched texels sit this fraction toward the triangle's centroid
TEST_BUDGET_PER_TEXEL = 16    # texel tests allowed per image texel (sum of triangle boxes)
EDGE_CLEARANCE_RADII = 0.5    # texel receivers' distance from triangle edges, in surfel radii
NORMAL_MIN_LENGTH = 1e-6      # interpolated normals shorter than this take the face's normal
DIVISION_FLOOR = 1e-30        # divisors are at least this (zero-length sums, flat triangles)
CREASE_DEGREES = 30.0         # texels keep their clearance from edges creased more than this
CREASE_COS = float(np.cos(np.radians(CREASE_DEGREES)))
NO_EDGE_ALTITUDE = float(np.finfo(np.float32).max)  # altitude of an edge that needs no clearance


@dataclass(frozen=True)
class TexelCoverage:
    """Which triangle each baked texel belongs to.

    - `size`: image width = height.
    - `texel`: int64 (R,), flat texel index y * size + x, ascending.
    - `triangle`: int64 (R,), row of the input triangles.
    - `bary`: float64 (R, 3), barycentric coordinates of the point baked for the texel.
    - `center_covered`: bool (R,), the texel's center lies in the triangle (else: touched).
    - `overlap_texels`: extra triangles over texel centers: a center strictly inside k > 1
      triangles counts k - 1 (UV overlaps).
    - `degenerate_triangles`: UV triangles of (almost) zero area, skipped.
    - `wrapped_triangles`: triangles with UVs outside 0..1 (wrapped).
    """

    size: int
    texel: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    center_covered: np.ndarray
    overlap_texels: int = 0
    degenerate_triangles: int = 0
    wrapped_triangles: int = 0

    @property
    def count(self) -> int:
        return int(self.texel.shape[0])

    def mask(self) -> np.ndarray:
        """bool (size, size): the texels that get a value."""
        mask = np.zeros(self.size * self.size, bool)
        mask[self.texel] = True
        return mask.reshape(self.size, self.size)


class UVTooLarge(ValueError):
    """The UV triangles cover far more texels than the image has (see `rasterize_uv`)."""


def check_image_size(size: int, name: str = "image_size") -> None:
    """Raise ValueError unless 1 <= size <= 65536 (Blender's own image limit)."""
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 1 <= size <= 65536:
        raise ValueError(f"{name}: expected an integer in [1, 65536], got {size!r}")


@dataclass(frozen=True)
class TexelBoxes:
    """The UV triangles of `rasterize_uv` as its texel tests see them (one row per triangle):
    `lo` int64 (T, 2), the first texel column and row of the triangle's box (unwrapped: may
    lie outside the image); `nx`, `ny` int64 (T,), the box's width and height in texels (0 for
    degenerate triangles); `coef` float32 (T, 4, 3), `_edge_coefficients` in the box's frame;
    the degenerate and wrapped counts. The device path (texels_device.py) tests the same."""

    lo: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    coef: np.ndarray
    degenerate: int
    wrapped: int


def texel_boxes(uv, size: int) -> TexelBoxes:
    """Check `uv` (float (T, 3, 2)) and `size` and place the triangles on the texel grid
    (see `TexelBoxes`); raises UVTooLarge when their boxes hold far more texels than the image."""
    check_image_size(size, "size")
    uv = _as("uv", uv, np.float64, (-1, 3, 2))
    if not np.all(np.isfinite(uv)):
        raise ValueError("uv: contains NaN or infinite values")
    shift = np.floor(uv.mean(axis=1))  # whole tiles, so every triangle sits near [0, 1]^2
    wrapped = int(np.count_nonzero(np.any((uv < 0) | (uv > 1), axis=(1, 2))))
    q = (uv - shift[:, None, :]) * size  # texel space: texel (x, y) spans [x, x+1] x [y, y+1]
    a, b, c = q[:, 0], q[:, 1], q[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    good = np.abs(area2) > 1e-12 * float(size) ** 2  # zero-area in UV: nothing to bake
    degenerate = int(np.count_nonzero(~good))
    lo = np.floor(q.min(axis=1)).astype(np.int64)
    hi = np.ceil(q.max(axis=1)).astype(np.int64)  # exclusive
    nx = np.where(good, np.maximum(hi[:, 0] - lo[:, 0], 0), 0)
    ny = np.where(good, np.maximum(hi[:, 1] - lo[:, 1], 0), 0)
    # UVs far outside 0..1 (a map scaled by 1e4) make boxes of billions of texels: refuse
    # before the work, which would otherwise take hours.
    tests = float(np.sum(nx.astype(np.float64) * ny))
    budget = TEST_BUDGET_PER_TEXEL * float(size) ** 2 + 4.0 * BATCH_CANDIDATES
    if tests > budget:
        raise UVTooLarge(f"its UV triangles span {tests:.3g} texels of a {size} x {size} image "
                         f"({tests / float(size) ** 2:.0f} images' worth: UVs far outside "
                         f"0..1, or a scaled UV map); pack the UV map into 0..1 (UV > Pack "
                         f"Islands) or use another UV map")
    # (T, 4, 3): A, B, C, reach per corner, in each triangle's box frame (small numbers)
    coef32 = _edge_coefficients(q - lo[:, None, :]).astype(np.float32)
    return TexelBoxes(lo, nx, ny, coef32, degenerate, wrapped)


def box_order(nx: np.ndarray, ny: np.ndarray) -> np.ndarray:
    """The triangles with a box, int64, in the order `rasterize_uv` tests them: by box width,
    then height, then row. Where several cover a texel's center, the last one in this order
    takes the texel."""
    live = np.flatnonzero(nx * ny > 0)
    return live[np.lexsort((live, ny[live], nx[live]))]


def finish_bary(b12: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """float64 (R, 3) barycentrics from coordinates 1 and 2 at the texel centers (float (R, 2)):
    as they are where the center is covered (`inside`), else the nearest point of the
    triangle, nudged BORDER_INSET toward its centroid."""
    bary = np.empty((b12.shape[0], 3))  # filled column by column: 14M texels, no temporaries
    bary[:, 1:] = b12
    np.subtract(1.0, bary[:, 1], out=bary[:, 0])
    bary[:, 0] -= bary[:, 2]
    outside = np.flatnonzero(~inside)
    if outside.size:
        clamped = np.clip(bary[outside], 0.0, None)
        clamped /= np.maximum(clamped.sum(axis=1, keepdims=True), DIVISION_FLOOR)
        bary[outside] = (1 - BORDER_INSET) * clamped + BORDER_INSET / 3.0
    return bary


def rasterize_uv(uv, size: int, cancel: Callable[[], bool] | None = None) -> TexelCoverage:
    """The texels of a `size` x `size` image covered or touched by the UV triangles `uv`
    (float (T, 3, 2)); see the module docstring. `cancel()` is asked between blocks of
    texel tests (BakeCancelled). The numpy twin of texels_device.rasterize_uv_device."""
    boxes = texel_boxes(uv, size)
    lo, nx, ny, coef32 = boxes.lo, boxes.nx, boxes.ny, boxes.coef
    n_texels = size * size
    owner = np.full(n_texels, -1, np.int32)   # triangle whose center test passed (last wins)
    bary12 = np.zeros((n_texels, 2), np.float32)  # its barycentrics 1 and 2 at the center
    strict_seen = np.zeros(n_texels, bool)
    strict_hits = [0]
    border: list[tuple[np.ndarray, ...]] = []
    order = box_order(nx, ny)
    # Runs of equal boxes, tested together (each run in ascending triangle order).
    cut = np.flatnonzero((np.diff(nx[order]) != 0) | (np.diff(ny[order]) != 0)) + 1
    for tris in np.split(order, cut) if order.size else []:
        bx, by = int(nx[tris[0]]), int(ny[tris[0]])
        rows = max(1, min(by, BATCH_CANDIDATES // bx))
        per_batch = max(1, BATCH_CANDIDATES // (bx * rows))
        for t0 in range(0, tris.size, per_batch):
            batch = tris[t0:t0 + per_batch]
            for y0 in range(0, by, rows):
                raise_if_cancelled(cancel)
                _test_block(batch, y0, min(rows, by - y0), bx, lo, coef32, size, owner,
                            bary12, strict_seen, strict_hits, border)
    # Texel centers strictly inside a second (third...) triangle: UV overlaps.
    overlap = int(strict_hits[0] - np.count_nonzero(strict_seen))
    del strict_seen
    texel = np.flatnonzero(owner >= 0)
    tri = owner[texel].astype(np.int64)
    b12 = bary12[texel]
    del bary12
    inside = np.ones(texel.shape[0], bool)
    if border:
        bt = np.concatenate([b[0] for b in border])
        free = owner[bt] < 0
        bt = bt[free]
        btri = np.concatenate([b[1] for b in border])[free]
        bscore = np.concatenate([b[2] for b in border])[free]
        bb12 = np.concatenate([b[3] for b in border])[free]
        # Per touched-only texel, the triangle it misses least (ties: lowest index).
        pick = np.lexsort((btri, -bscore, bt))
        first = np.ones(pick.shape[0], bool)
        first[1:] = bt[pick][1:] != bt[pick][:-1]
        pick = pick[first]
        texel = np.concatenate([texel, bt[pick]])
        tri = np.concatenate([tri, btri[pick].astype(np.int64)])
        b12 = np.concatenate([b12, bb12[pick]])
        inside = np.concatenate([inside, np.zeros(pick.shape[0], bool)])
        sort = np.argsort(texel, kind="stable")
        texel, tri, b12, inside = texel[sort], tri[sort], b12[sort], inside[sort]
    return TexelCoverage(size, texel.astype(np.int64), tri, finish_bary(b12, inside), inside,
                         overlap, boxes.degenerate, boxes.wrapped)


def _edge_coefficients(q: np.ndarray) -> np.ndarray:
    """Per triangle (T, 3, 2) of either winding, float64 (T, 4, 3): barycentric coordinate i
    of a point p is A_i p_x + B_i p_y + C_i (rows 0, 1, 2); row 3 is how far (in the same
    units) coordinate i drops over half a texel square: the conservative test's allowance."""
    a, b, c = q[:, 0], q[:, 1], q[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    inv = 1.0 / np.where(area2 != 0, area2, 1.0)
    out = np.empty((q.shape[0], 4, 3))
    for i in range(3):  # coordinate i: signed area of the opposite edge and the point
        e0, e1 = q[:, (i + 1) % 3], q[:, (i + 2) % 3]
        ex, ey = e1[:, 0] - e0[:, 0], e1[:, 1] - e0[:, 1]
        out[:, 0, i] = -ey * inv
        out[:, 1, i] = ex * inv
        out[:, 2, i] = (ey * e0[:, 0] - ex * e0[:, 1]) * inv
        out[:, 3, i] = 0.5 * (np.abs(ex) + np.abs(ey)) * np.abs(inv)
    return out


def _test_block(tris: np.ndarray, y0: int, rows: int, width: int, lo: np.ndarray,
                coef: np.ndarray, size: int, owner: np.ndarray, bary12: np.ndarray,
                strict_seen: np.ndarray, strict_hits: list, border: list) -> None:
    """Test rows y0 .. y0 + rows of the (equal-sized) boxes of `tris` by broadcasting (no
    per-texel index arithmetic): covered texels get their triangle in `owner` and barycentrics
    in `bary12`; strictly covered ones are marked in `strict_seen` and counted in
    `strict_hits[0]`; touched-only candidates are appended to `border`."""
    px = np.arange(width, dtype=np.float32) + 0.5
    py = np.arange(y0, y0 + rows, dtype=np.float32) + 0.5
    c = coef[tris]  # (n, 4, 3)
    weights, touched = [], None
    for i in range(3):
        w = (c[:, 0, i, None, None] * px[None, None, :]
             + (c[:, 1, i, None, None] * py[None, :, None] + c[:, 2, i, None, None]))
        t = w >= -c[:, 3, i, None, None]
        touched = t if touched is None else touched & t
        weights.append(w)
    score = np.minimum(np.minimum(weights[0], weights[1]), weights[2])
    row = np.mod(lo[tris, 1, None] + np.arange(y0, y0 + rows), size) * size  # (n, rows)
    col = np.mod(lo[tris, 0, None] + np.arange(width), size)                  # (n, width)
    texel = row[:, :, None] + col[:, None, :]
    inside = score >= 0.0
    hit = texel[inside]
    owner[hit] = np.repeat(tris, np.count_nonzero(inside, axis=(1, 2)))
    bary12[hit, 0] = weights[1][inside]
    bary12[hit, 1] = weights[2][inside]
    strict = texel[score > OVERLAP_EPS]
    strict_seen[strict] = True
    strict_hits[0] += strict.size
    edge = touched & ~inside
    if np.any(edge):
        border.append((texel[edge], np.repeat(tris, np.count_nonzero(edge, axis=(1, 2))),
                       score[edge], np.column_stack([weights[1][edge], weights[2][edge]])))


def edge_clearance(bary: np.ndarray, altitude: np.ndarray, clearance: float) -> np.ndarray:
    """Barycentrics moved inside their triangle so the point is at least `clearance` from
    each edge line (at most a third of the triangle's altitude there, the centroid's): those
    that already are stay as they are, the others move toward the centroid.
    `bary` float (R, 3); `altitude` float (R, 3), the triangle's altitude onto the edge
    opposite each corner. float32 for float32 `bary`, else float64 (R, 3)."""
    w = np.asarray(bary)
    w = w if w.dtype == np.float32 else w.astype(np.float64)
    altitude = np.asarray(altitude, w.dtype)
    t = np.minimum(clearance / np.maximum(altitude, DIVISION_FLOOR), 1.0 / 3.0)
    excess = np.maximum(w - t, 0.0)
    room = excess.sum(axis=1, keepdims=True)
    scale = (1.0 - t.sum(axis=1, keepdims=True)) / np.maximum(room, DIVISION_FLOOR)
    return np.where(room > 0, t + excess * scale, w.dtype.type(1.0 / 3.0))


def triangle_frames(tp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle (float32 (T, 3, 3), world space), once (a 4096^2 image has 14M texels on
    200k triangles): its unit geometric normal and the altitude onto the edge opposite each
    corner, float32 (T, 3) each (float64 inside)."""
    edge = np.stack([tp[:, 2] - tp[:, 1], tp[:, 0] - tp[:, 2], tp[:, 1] - tp[:, 0]],
                    axis=1).astype(np.float64)
    cross = np.cross(edge[:, 1], edge[:, 2])
    twice_area = np.linalg.norm(cross, axis=1)
    geometric = (cross / np.maximum(twice_area, DIVISION_FLOOR)[:, None]).astype(np.float32)
    altitude = (twice_area[:, None] / np.maximum(np.linalg.norm(edge, axis=2), DIVISION_FLOOR)
                ).astype(np.float32)
    # An edge the triangle shares with a neighbor in (almost) its plane is no edge of the
    # surface: no clearance from it (its altitude "infinite"), so the texels of a finely
    # tessellated smooth mesh are not all pulled to their triangles' centroids.
    altitude[smooth_shared_edges(tp, geometric)] = NO_EDGE_ALTITUDE
    return geometric, altitude


def smooth_shared_edges(tp: np.ndarray, geometric: np.ndarray) -> np.ndarray:
    """bool (T, 3): edge i of each triangle (the one opposite corner i) is shared with
    exactly one other triangle (corners at the same positions) whose face normal is within
    CREASE_DEGREES of its own. Boundary edges, creases and edges of three or more triangles
    are False: texels keep their clearance from those."""
    count = tp.shape[0]
    smooth = np.zeros((count, 3), bool)
    if count < 2:
        return smooth
    corners = np.ascontiguousarray(tp, np.float32).reshape(-1, 3) + np.float32(0.0)  # -0 = 0
    _, vertex = np.unique(corners.view(np.dtype((np.void, 12))).ravel(), return_inverse=True)
    vertex = vertex.reshape(count, 3).astype(np.int64)
    a, b = vertex[:, [1, 2, 0]], vertex[:, [2, 0, 1]]
    key = (np.minimum(a, b) * (int(vertex.max()) + 1) + np.maximum(a, b)).ravel()
    order = np.argsort(key, kind="stable")
    k = key[order]
    start = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))  # runs of one edge
    two = start[np.diff(np.concatenate([start, [k.size]])) == 2]
    first, second = order[two], order[two + 1]
    t1, t2 = first // 3, second // 3
    alike = np.einsum("ij,ij->i", geometric[t1], geometric[t2]) >= CREASE_COS
    alike &= t1 != t2
    flat = smooth.ravel()
    flat[first[alike]] = True
    flat[second[alike]] = True
    return flat.reshape(count, 3)


def texel_receivers(coverage: TexelCoverage, triangle_position, triangle_normal,
                    albedo=None, min_edge_distance: float = 0.0) -> Receivers:
    """One receiver per texel of `coverage`, in its order.

    `triangle_position` float (T, 3, 3) and `triangle_normal` (T, 3, 3): the triangles that
    were rasterized (same rows as their UVs), world space, corner normals as the mesh shades
    them. `albedo`: float (R, 3) per texel for the COLOR pass (default white).
    `min_edge_distance`: texels nearer a triangle edge than this (world units) are baked that
    far inside it (`edge_clearance`): a texel 0.4 mm above the floor at a box's bottom edge
    sees the floor's surfels, which stand for pieces a centimeter wide, as a black wall; a few
    millimeters up it sees the lit floor, as Cycles does at the edge.
    """
    tp, tn = texel_triangles(coverage, triangle_position, triangle_normal)
    geometric, altitude = triangle_frames(tp)
    position = np.empty((coverage.count, 3), np.float32)
    normal = np.empty((coverage.count, 3), np.float32)
    geometric_normal = np.empty((coverage.count, 3), np.float32)
    step = 1 << 21  # texels per chunk: bounded temporaries for images of any size
    for lo in range(0, coverage.count, step):
        hi = min(lo + step, coverage.count)
        tri = coverage.triangle[lo:hi]
        w = coverage.bary[lo:hi].astype(np.float32)
        if min_edge_distance > 0:
            w = edge_clearance(w, altitude[tri], min_edge_distance)
        corners, corner_normals = tp[tri], tn[tri]  # (n, 3, 3)
        position[lo:hi] = np.einsum("ij,ijk->ik", w, corners)
        n = np.einsum("ij,ijk->ik", w, corner_normals)
        length = np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
        n = np.where(length > NORMAL_MIN_LENGTH, n / np.maximum(length, DIVISION_FLOOR),
                     geometric[tri])
        normal[lo:hi] = n
        # The plane that bounds the light a texel receives, as for vertex receivers: the
        # face's own where the shading normal leans away from it (a smooth-shaded edge).
        geometric_normal[lo:hi] = geometric_normals(n, geometric[tri])
    return texel_receivers_of(position, normal, geometric_normal, albedo)


def texel_triangles(coverage: TexelCoverage, triangle_position, triangle_normal
                    ) -> tuple[np.ndarray, np.ndarray]:
    """`texel_receivers`' triangles, checked against `coverage`: float32 (T, 3, 3) corner
    positions and corner normals (its device twin takes the same)."""
    tp = _as("triangle_position", triangle_position, np.float32, (-1, 3, 3))
    tn = _as("triangle_normal", triangle_normal, np.float32, (tp.shape[0], 3, 3))
    if coverage.count and coverage.triangle.max() >= tp.shape[0]:
        raise ValueError("coverage: triangle index outside triangle_position")
    return tp, tn


def texel_receivers_of(position: np.ndarray, normal: np.ndarray,
                       geometric_normal: np.ndarray, albedo=None) -> Receivers:
    """The texel receivers (float32 (R, 3) each) with `albedo` (default white) and no inset."""
    count = position.shape[0]
    if albedo is None:
        albedo = np.ones((count, 3), np.float32)
    return Receivers(position=position, normal=normal, albedo=albedo,
                     inset=np.zeros((count, 3), np.float32), geometric_normal=geometric_normal)


_NEIGHBORS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def extend_margin(values, filled, margin: int) -> np.ndarray:
    """`values` (H, W, C) with the texels outside `filled` (bool (H, W)) within `margin`
    rings of it set to the mean of their filled 8-neighbors, ring by ring (a breadth-first
    walk: each ring costs only its own texels). Filled texels are returned unchanged; texels
    farther out keep their input value. float32 (H, W, C)."""
    values = np.array(values, np.float32, copy=True)
    h, w = values.shape[:2]
    channels = values.shape[2] if values.ndim == 3 else 1
    flat = values.reshape(h * w, channels)
    done = np.array(filled, bool).reshape(h * w).copy()
    if margin <= 0 or not done.any() or done.all():
        return values
    frontier = _first_ring(done.reshape(h, w))
    for _ in range(int(margin)):
        if frontier.size == 0:
            break
        y, x = np.divmod(frontier, w)
        total = np.zeros((frontier.size, channels), np.float64)
        count = np.zeros(frontier.size, np.float64)
        for dy, dx in _NEIGHBORS:
            ny, nx = y + dy, x + dx
            ok = (ny >= 0) & (ny < h) & (nx >= 0) & (nx < w)
            idx = np.where(ok, ny * w + nx, 0)
            use = ok & done[idx]
            total += np.where(use[:, None], flat[idx], 0.0)
            count += use
        flat[frontier] = (total / np.maximum(count, 1.0)[:, None]).astype(np.float32)
        done[frontier] = True
        frontier = _ring(frontier, done, h, w)
    return values


def _first_ring(filled: np.ndarray) -> np.ndarray:
    """Flat indices of the unfilled texels with a filled 8-neighbor (whole-image shifts of a
    boolean mask: cheap even when millions of texels are filled)."""
    h, w = filled.shape
    padded = np.zeros((h + 2, w + 2), bool)
    padded[1:-1, 1:-1] = filled
    near = np.zeros((h, w), bool)
    for dy, dx in _NEIGHBORS:
        near |= padded[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx]
    return np.flatnonzero(near & ~filled)


def _ring(cells: np.ndarray, done: np.ndarray, h: int, w: int) -> np.ndarray:
    """The not-yet-filled 8-neighbors of `cells` (flat indices), unique, ascending."""
    y, x = np.divmod(cells, w)
    parts = []
    for dy, dx in _NEIGHBORS:
        ny, nx = y + dy, x + dx
        ok = (ny >= 0) & (ny < h) & (nx >= 0) & (nx < w)
        idx = ny[ok] * w + nx[ok]
        parts.append(idx[~done[idx]])
    return np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)


BYTES_PER_TEXEL_RASTER = 16   # owner, barycentrics, overlap flag, per texel of one image
BYTES_PER_RECEIVER = 160      # receiver arrays, their reordering and the gather's output
BYTES_PER_IMAGE_TEXEL = 28    # the baked float image plus the RGBA copy handed to Blender


def image_bake_bytes(size: int, objects: int) -> int:
    """Host memory an image bake of `objects` images of `size` x `size` may need at its peak
    (every texel a receiver: the worst case)."""
    texels = int(size) * int(size)
    return texels * (BYTES_PER_TEXEL_RASTER + objects * (BYTES_PER_RECEIVER
                                                           + BYTES_PER_IMAGE_TEXEL))


def available_host_memory() -> int | None:
    """Bytes of memory available to this process now, or None when the system does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import os

    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        pass
    try:  # Windows
        import ctypes

        class _Status(ctypes.Structure):
            _fields_ = [("length", ctypes.c_ulong), ("load", ctypes.c_ulong),
                        ("total", ctypes.c_ulonglong), ("available", ctypes.c_ulonglong),
                        ("page_total", ctypes.c_ulonglong), ("page_free", ctypes.c_ulonglong),
                        ("virtual_total", ctypes.c_ulonglong),
                        ("virtual_free", ctypes.c_ulonglong), ("extended", ctypes.c_ulonglong)]

        status = _Status()
        status.length = ctypes.sizeof(_Status)
        if ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):
            return int(status.available)
    except (AttributeError, OSError):
        pass
    return None
