"""Surfels: the scene's surfaces as disks of roughly uniform size.

How it works
------------
A target disk area `a0` comes from the settings (`surfel_size`, or the total area divided by
`surfel_budget`). A triangle of area `A >= a0 / 2` is cut into `k * k` congruent
sub-triangles (`k = ceil(sqrt(A / 2 a0))`: pieces between a0 / 2 and 2 a0), and each becomes
one surfel at its centroid with area `A / k^2`; so does a smaller sliver whose longest edge is
longer than a surfel's diameter. Other triangles smaller than `a0 / 2` share: they
are grouped (by cell, normal direction, object and material, then in equal-area runs along a
Morton curve; see `_merge_small`) and each group becomes one surfel whose area is the group's
total, placed at the area-weighted centroid. Either way every surfel's area is an exact share
of the surface: the areas of the surfels of a mesh sum to the mesh's area (tested). With
textured materials (`SceneArrays.albedo_maps`), a surfel's albedo is the mean of the texture
over what it stands for (four points per piece; area-weighted over a merged group), so the
light it bounces has the color the surface has on average there.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .errors import PbgiError
from .frame import unit_vectors
from .kdtree import morton_code
from .scene import SceneArrays
from .settings import BakeSettings
from .texels import available_host_memory


@dataclass(frozen=True)
class Surfels:
    """Disks covering the scene (surfel order: as generated, no spatial meaning).

    - `position`: float32 (S, 3), disk center on the surface.
    - `normal`: float32 (S, 3), unit normal (interpolated shading normal).
    - `area`: float32 (S,), disk area; `radius` = sqrt(area / pi).
    - `albedo`: float32 (S, 3), diffuse albedo.
    - `emission`: float32 (S, 3), emitted radiance.
    - `triangle`: int32 (S,), a source triangle (the largest one for merged surfels).
    - `piece`: float32 (S, 3, 3) or None: the sub-triangle each surfel stands for; NaN rows for
      merged surfels, which are no single triangle.
    - `twin`: bool (S,) or None: backward copies of emissive surfels (`with_back_emission`),
      which emit but cover nothing (the surfel they copy covers both sides).
    """

    position: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    albedo: np.ndarray
    emission: np.ndarray
    triangle: np.ndarray
    piece: np.ndarray | None = None
    twin: np.ndarray | None = None

    @property
    def count(self) -> int:
        return int(self.area.shape[0])

    @property
    def is_piece(self) -> np.ndarray:
        """bool (S,): the surfel stands for one triangle piece (`piece` row is finite)."""
        if self.piece is None:
            return np.zeros(self.count, bool)
        return np.all(np.isfinite(self.piece.reshape(-1, 9)), axis=1)

    @property
    def radius(self) -> np.ndarray:
        return np.sqrt(self.area / np.float32(np.pi)).astype(np.float32)

    def subset(self, keep: np.ndarray) -> Surfels:
        """The surfels where `keep` (bool (S,)) is set, in their order."""
        return Surfels(**{f.name: None if getattr(self, f.name) is None
                          else getattr(self, f.name)[keep] for f in fields(self)})


def with_back_emission(surfels: Surfels) -> Surfels:
    """`surfels` plus, for every emissive one, a twin facing the other way that only emits
    (albedo 0, same emission, area and piece): Cycles' Emission shader shines from both sides
    of a face (a wall just behind an emissive panel is lit by the panel's back), while a
    surfel shines only toward its normal. Twins come after the originals."""
    emissive = np.flatnonzero(np.any(surfels.emission > 0, axis=1))
    if emissive.size == 0:
        return surfels

    def both(a, twin=None):
        return np.concatenate([a, a[emissive] if twin is None else twin])

    return Surfels(position=both(surfels.position), normal=both(surfels.normal,
                                                                -surfels.normal[emissive]),
                   area=both(surfels.area), albedo=both(surfels.albedo,
                                                        np.zeros((emissive.size, 3),
                                                                 np.float32)),
                   emission=both(surfels.emission), triangle=both(surfels.triangle),
                   piece=None if surfels.piece is None else both(surfels.piece),
                   twin=np.arange(surfels.count + emissive.size) >= surfels.count)


def target_surfel_area(scene: SceneArrays, settings: BakeSettings) -> float:
    """Disk area a0 the settings ask for."""
    if settings.surfel_size > 0:
        return float(np.pi * (0.5 * settings.surfel_size) ** 2)
    total = float(scene.triangle_area().sum())
    return total / settings.surfel_budget if total > 0 else 1.0


def target_surfel_radius(scene: SceneArrays, settings: BakeSettings) -> float:
    """Radius of the disk of area `target_surfel_area`: the scale the bake's offsets and
    insets are given in."""
    return float(np.sqrt(target_surfel_area(scene, settings) / np.pi))


def _subdivision(k: int) -> np.ndarray:
    """Barycentric (u, v) of the corners of the k*k sub-triangles. float64 (k*k, 3, 2)."""
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    up = (i + j) < k
    i0, j0 = i[up], j[up]
    upright = np.stack([np.column_stack([i0, j0]), np.column_stack([i0 + 1, j0]),
                        np.column_stack([i0, j0 + 1])], axis=1)
    down = (i + j) < k - 1
    i1, j1 = i[down], j[down]
    inverted = np.stack([np.column_stack([i1 + 1, j1]), np.column_stack([i1 + 1, j1 + 1]),
                         np.column_stack([i1, j1 + 1])], axis=1)
    return np.concatenate([upright, inverted]).astype(np.float64) / k


MAX_SURFELS = 50_000_000  # the Surfel Budget's maximum
BYTES_PER_SURFEL = 600  # host peak per surfel: records, pieces, the tree, bounce arrays


def check_surfel_count(scene: SceneArrays, settings: BakeSettings,
                       area: np.ndarray | None = None) -> None:
    """`PbgiError` before anything is allocated when the settings ask for more surfels than
    MAX_SURFELS or than this machine's free memory holds (a tiny Surfel Size on a big scene:
    13.5 GiB and a long wait before a MemoryError, before). `area`: the scene's triangle
    areas, when the caller has them."""
    area = scene.triangle_area() if area is None else area
    a0 = target_surfel_area(scene, settings)
    count = float(np.sum(np.maximum(area[area > 0] / a0, 0.0))) + float(np.count_nonzero(area))
    need = count * BYTES_PER_SURFEL
    have = available_host_memory()
    if count > MAX_SURFELS or (have is not None and need > have):
        what = (f"Surfel Size {settings.surfel_size:g}" if settings.surfel_size > 0
                else f"Surfel Budget {settings.surfel_budget:,}")
        memory = f" and {have / 2**30:.1f} GiB are free" if have is not None else ""
        raise PbgiError(f"{what} makes about {count:,.0f} surfels for this scene, which need "
                        f"about {need / 2**30:.1f} GiB of memory{memory} (at most "
                        f"{MAX_SURFELS:,} surfels); raise Surfel Size, or set it to 0 to use "
                        f"the Surfel Budget (Advanced panel)")


def make_surfels(scene: SceneArrays, settings: BakeSettings) -> Surfels:
    """Cover every triangle of `scene` with surfels (see the module docstring)."""
    area = scene.triangle_area()
    check_surfel_count(scene, settings, area)
    a0 = target_surfel_area(scene, settings)
    tv = scene.triangle_vertices.astype(np.float64)
    tn = scene.triangle_normals.astype(np.float64)
    keep = area > 0
    # Slivers (small area, but an edge longer than a surfel's diameter: fans of a disk or a
    # cap, long thin strips) stay surfels of their own: merged, their disk sat at the group's
    # centroid and left the fan's center and the strip's ends uncovered (a point 5 cm under a
    # 40 m fan-triangulated disk saw 2% of it). At most as many as the budget asks for.
    longest = np.max(np.sum((tv - np.roll(tv, 1, axis=1)) ** 2, axis=2), axis=1)
    sliver = keep & (area < 0.5 * a0) & (longest > 4.0 * a0 / np.pi)
    if np.count_nonzero(sliver) > max(1.0, float(area[keep].sum()) / a0):
        sliver[:] = False
    big = np.flatnonzero(keep & ((area >= 0.5 * a0) | sliver))
    small = np.flatnonzero(keep & (area < 0.5 * a0) & ~sliver)

    textured = scene.albedo_maps is not None and scene.albedo_maps.textured
    pos_parts, nrm_parts, area_parts, tri_parts, piece_parts = [], [], [], [], []
    albedo_parts: list[np.ndarray] = []
    if big.size:
        # Pieces between a0 / 2 and 2 a0: a triangle just above a0 stays one surfel instead of
        # four quarters, so the count stays within [B / 2, 2 B] whatever the tessellation.
        k_all = np.maximum(1, np.ceil(np.sqrt(area[big] / (2 * a0)) - 1e-9)).astype(np.int64)
        for k in np.unique(k_all):
            tris = big[k_all == k]
            corners = _subdivision(int(k))  # (k*k, 3, 2)
            wc = np.concatenate([1 - corners.sum(axis=2, keepdims=True), corners], axis=2)
            w = wc.mean(axis=1)  # barycentric weights of the pieces' centroids, (k*k, 3)
            p = np.einsum("sc,tcx->tsx", w, tv[tris]).reshape(-1, 3)
            n = np.einsum("sc,tcx->tsx", w, tn[tris]).reshape(-1, 3)
            piece_parts.append(np.einsum("sqc,tcx->tsqx", wc, tv[tris]).reshape(-1, 3, 3))
            pos_parts.append(p)
            nrm_parts.append(n)
            area_parts.append(np.repeat(area[tris] / (k * k), w.shape[0]))
            tri_parts.append(np.repeat(tris, w.shape[0]))
            if textured:
                albedo_parts.append(_piece_albedo(scene, tris, wc))
    if small.size:
        small_tv = tv[small]
        p, n, a, t, group = _merge_small(scene, small, area[small], small_tv, tn[small], a0)
        pos_parts += [p]
        nrm_parts += [n]
        area_parts += [a]
        tri_parts += [t]
        # A group of one triangle is that triangle: its surfel keeps it as its piece, so the
        # gather draws it exactly up close. As a disk it reached past the triangle's edges
        # (a table leg's 4 cm top, under the table, hid 12% of the sky from the table's side
        # face right above it: Cycles 0.91, pbgi 0.78).
        alone = np.bincount(group, minlength=len(a)) == 1
        piece = np.full((len(a), 3, 3), np.nan)
        piece[group[alone[group]]] = small_tv[alone[group]]
        piece_parts += [piece]
        if textured:
            albedo_parts.append(_group_albedo(scene, small, area[small], group, len(a)))
    if not pos_parts:
        z3 = np.zeros((0, 3), np.float32)
        return Surfels(z3, z3, np.zeros(0, np.float32), z3, z3, np.zeros(0, np.int32),
                       np.zeros((0, 3, 3), np.float32))
    position = np.concatenate(pos_parts)
    normal = unit_vectors(np.concatenate(nrm_parts))
    triangle = np.concatenate(tri_parts).astype(np.int32)
    material = scene.triangle_material[triangle]
    albedo = (np.concatenate(albedo_parts).astype(np.float32) if textured
              else scene.material_albedo[material])
    return Surfels(
        position=position.astype(np.float32),
        normal=normal.astype(np.float32),
        area=np.concatenate(area_parts).astype(np.float32),
        albedo=albedo,
        emission=scene.material_emission[material],
        triangle=triangle,
        piece=np.concatenate(piece_parts).astype(np.float32),
    )


# Barycentric points (inside a triangle) whose mean stands for the triangle's mean albedo: the
# centroid and the midpoints between it and each corner (a box filter over the piece).
_ALBEDO_POINTS = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                           [1 / 6, 1 / 6, 2 / 3]])


def _piece_albedo(scene: SceneArrays, tris: np.ndarray, wc: np.ndarray) -> np.ndarray:
    """Mean textured albedo over each piece of `tris` (pieces: barycentric corners `wc`,
    (P, 3, 3)), in the order of `make_surfels` (triangle-major). float64 (len(tris) * P, 3)."""
    points = np.einsum("qc,pcx->pqx", _ALBEDO_POINTS, wc)  # (P, Q, 3) barycentrics
    p, q = points.shape[:2]
    tri = np.repeat(tris, p * q)
    bary = np.broadcast_to(points, (tris.shape[0], p, q, 3)).reshape(-1, 3)
    return scene.albedo_at(tri, bary).reshape(-1, q, 3).mean(axis=1)


def _group_albedo(scene: SceneArrays, tris: np.ndarray, area: np.ndarray, group: np.ndarray,
                  groups: int) -> np.ndarray:
    """Area-weighted mean textured albedo of the merged groups. float64 (groups, 3)."""
    q = _ALBEDO_POINTS.shape[0]
    per_tri = scene.albedo_at(np.repeat(tris, q), np.tile(_ALBEDO_POINTS, (tris.shape[0], 1)))
    per_tri = per_tri.reshape(-1, q, 3).mean(axis=1)
    total = np.bincount(group, weights=area, minlength=groups)
    return np.column_stack([np.bincount(group, weights=area * per_tri[:, c], minlength=groups)
                            for c in range(3)]) / total[:, None]


def _merge_small(scene: SceneArrays, tris: np.ndarray, area: np.ndarray, tv: np.ndarray,
                 tn: np.ndarray, a0: float):
    """Group small triangles into shared surfels of about `a0` each, with exact total areas.

    Triangles are binned by coarse cell (edge 2 sqrt(a0)), normal direction, object and
    material; inside a bin they are ordered along a Morton curve and cut into
    round(bin area / a0) runs of equal area, so a tilted or curved surface that crosses a cell
    in a sliver does not leave sliver-sized surfels behind.
    """
    centroid = tv.mean(axis=1)
    normal = unit_vectors(tn.mean(axis=1))
    cell = np.floor(centroid / (2.0 * np.sqrt(a0))).astype(np.int64)
    ndir = np.round(normal * 1.5).astype(np.int64)  # about 45-degree normal buckets
    key = np.column_stack([cell, ndir, scene.triangle_object[tris],
                           scene.triangle_material[tris]])
    _, bin_of = np.unique(key, axis=0, return_inverse=True)
    bin_of = bin_of.reshape(-1)
    fine = np.floor((centroid - centroid.min(axis=0)) / (0.25 * np.sqrt(a0))).astype(np.int64)
    order = np.lexsort((morton_code(fine), bin_of))
    b, a = bin_of[order], area[order]
    bins = int(b.max()) + 1
    bin_area = np.bincount(b, weights=a, minlength=bins)
    runs = np.maximum(1, np.round(bin_area / a0)).astype(np.int64)
    run_offset = np.concatenate([[0], np.cumsum(runs)[:-1]])
    csum = np.cumsum(a)
    bin_start = np.concatenate([[0.0], np.cumsum(bin_area)[:-1]])
    middle = csum - 0.5 * a - bin_start[b]  # area before this triangle's middle, in its bin
    local = np.minimum(runs[b] - 1, np.floor(middle / bin_area[b] * runs[b]).astype(np.int64))
    group = np.empty_like(b)
    group[order] = run_offset[b] + local
    _, group = np.unique(group, return_inverse=True)  # drop runs that got no triangle
    group = group.reshape(-1)
    g = int(group.max()) + 1
    total = np.bincount(group, weights=area, minlength=g)
    pos = np.column_stack([np.bincount(group, weights=area * centroid[:, c], minlength=g)
                           for c in range(3)]) / total[:, None]
    nrm = np.column_stack([np.bincount(group, weights=area * normal[:, c], minlength=g)
                           for c in range(3)])
    # The representative triangle is the largest of the group (its material is the group's).
    order = np.lexsort((-area, group))
    first = order[np.searchsorted(group[order], np.arange(g))]
    return pos, nrm, total, tris[first], group
