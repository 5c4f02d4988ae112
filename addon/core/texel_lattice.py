"""The gathered light of an image bake at fewer texels: a coarse lattice, refined where needed.

How it works
------------
An image bake has one receiver per covered texel, far more than the surfels resolve: at 4096^2
a surfel of the default budget spans ten texels or more, and the gather's result, built from
those surfels, varies on their scale. So the gather runs level by level (docs/design.md
section 11). At step s (a power of two; the first is the largest whose s texels span at most
`STEP_RADII` surfel radii, `lattice_step`), the texels still without a value are grouped in
2s x 2s blocks (their column and row rounded down to multiples of 2s); where a block's 3 x 3
samples, s texels apart, are all covered texels of the same image, they are gathered (once
each), and a texel of the block takes the bilinear interpolation of the four samples around it
if

- the light is near linear across the block: every second difference along its rows and
  columns (v0 - 2 v1 + v2) within `tolerance` of the samples' level (or of `FLOOR_FRACTION`
  of the image's mean, in the dark), so a gradient interpolates (exactly, were it linear:
  the error of a bend of that size is an eighth of it) while a contact shadow, a closed
  shell's edge or a color bleed's rim refines, and
- the samples lie on one smooth piece: every normal within `NORMAL_COS` of the center's (a
  crease inside one UV island refines), each row's and column's two steps alike in length
  and nearly straight (samples on two islands that happen to be neighbors in the image
  never mix), and no receiver of the block is one the caller marks `must_gather` (bake.py:
  those not wholly open, at contact and inside closed shells, whose light changes within a
  texel).

Other texels wait for the next step, s / 2; at step 1 every texel left is gathered itself. A
sample is always gathered, never interpolated. Direct light is not interpolated (bake.py
traces it, and runs the enclosure test, at every texel: hard shadows are sharp); only the
gather runs at the lattice's texels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .validate import as_array as _as

STEP_RADII = 1.0
"""The first step spans at most this many surfel radii: the gather varies on the surfels'
scale, so samples one radius apart miss nothing the gather itself resolves (measured:
docs/design.md section 11)."""
MAX_STEP = 16
"""The first step is at most this many texels."""
DEFAULT_TOLERANCE = 0.01
"""A block whose samples' second differences are within 1% of their level interpolates
(measured: docs/design.md section 11)."""
FLOOR_FRACTION = 0.25
"""Below this fraction of the image's mean gathered light, the tolerance is relative to that
level instead: dark samples need not bend less than 1% of themselves."""
NORMAL_COS = float(np.cos(np.radians(10.0)))
"""A block interpolates only where every sample's normal is within 10 degrees of its
center's."""
POSITION_TOLERANCE = 0.5
"""A block's rows and columns of sample positions bend (p0 - 2 p1 + p2) by at most this
fraction of their shorter step (texel receivers kept clear of creases sit up to half a surfel
radius off their texel's center, so this only separates pieces, it does not measure
curvature)."""
EDGE_RATIO = 2.0
"""The two steps of a block's row or column of samples differ in length by at most this
factor."""
SPACING_SAMPLES = 200_000
"""Texels per image sampled for the world size of a texel."""
INTERPOLATE_BATCH = 1 << 21
"""Texels interpolated per batch (bounded temporaries at any image size)."""


@dataclass(frozen=True)
class TexelLattice:
    """Where each receiver of an image bake sits in its image.

    - `image`: int32 (R,), the image (0 .. I - 1). Each baked object takes an index of its
      own, even where objects share one image, so their texels never mix.
    - `x`, `y`: int32 (R,), the texel's column and row (0 .. size - 1).
    - `sizes`: int64 (I,), each image's width (= height) in texels.
    """

    image: np.ndarray
    x: np.ndarray
    y: np.ndarray
    sizes: np.ndarray

    def __post_init__(self) -> None:
        image = _as("TexelLattice.image", self.image, np.int32, (-1,))
        x = _as("TexelLattice.x", self.x, np.int32, (image.shape[0],))
        y = _as("TexelLattice.y", self.y, np.int32, (image.shape[0],))
        sizes = _as("TexelLattice.sizes", self.sizes, np.int64, (-1,))
        if image.size and (image.min() < 0 or image.max() >= sizes.size):
            raise ValueError("TexelLattice.image: an index outside sizes")
        if image.size:
            size = sizes[image]
            if x.min() < 0 or y.min() < 0 or np.any(x >= size) or np.any(y >= size):
                raise ValueError("TexelLattice.x, y: a texel outside its image")
        for name, value in (("image", image), ("x", x), ("y", y), ("sizes", sizes)):
            object.__setattr__(self, name, value)

    @property
    def count(self) -> int:
        return int(self.image.shape[0])

    @classmethod
    def of_images(cls, texels: list[tuple[np.ndarray, int]]) -> TexelLattice:
        """The lattice of receivers made image by image: `texels` holds, in receiver order,
        each image's flat texel indices (int (R_i,), y * size + x, e.g. `TexelCoverage.texel`)
        and its size."""
        parts = [np.asarray(t, np.int64) for t, _ in texels]
        sizes = np.array([int(s) for _, s in texels], np.int64)
        image = np.concatenate([np.full(p.size, i, np.int32) for i, p in enumerate(parts)]
                               or [np.zeros(0, np.int32)])
        flat = np.concatenate(parts or [np.zeros(0, np.int64)])
        size = sizes[image] if image.size else np.zeros(0, np.int64)
        return cls(image, (flat % np.maximum(size, 1)).astype(np.int32),
                   (flat // np.maximum(size, 1)).astype(np.int32), sizes)

    def row_map(self) -> RowMap:
        """Texel -> receiver row lookups (-1: no receiver)."""
        return RowMap(self)


class RowMap:
    """Receiver row of any texel of a lattice: one int32 per texel of every image."""

    def __init__(self, lattice: TexelLattice):
        self.sizes = lattice.sizes
        self.offset = np.concatenate([[0], np.cumsum(lattice.sizes ** 2)]).astype(np.int64)
        self.rows = np.full(int(self.offset[-1]), -1, np.int32)
        self.rows[self.offset[lattice.image] + lattice.y.astype(np.int64) * self.sizes[
            lattice.image] + lattice.x] = np.arange(lattice.count, dtype=np.int32)

    def at(self, image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """int64 rows of texels (x, y) of `image` (int arrays of one shape); -1 outside the
        image or where no receiver is."""
        size = self.sizes[image]
        inside = (x >= 0) & (y >= 0) & (x < size) & (y < size)
        key = self.offset[image] + np.where(inside, y, 0) * size + np.where(inside, x, 0)
        return np.where(inside, self.rows[key], -1).astype(np.int64)


def texel_spacing(lattice: TexelLattice, position: np.ndarray,
                  lookup: RowMap | None = None) -> np.ndarray:
    """float64 (I,): each image's median world distance between texels side by side (0 where
    no two are), from up to SPACING_SAMPLES texels per image (evenly spread over each).
    `lookup`: the lattice's `row_map()`, if made already."""
    lookup = lookup or lattice.row_map()
    per_image = np.bincount(lattice.image, minlength=lattice.sizes.size)
    stride = np.maximum(per_image // SPACING_SAMPLES, 1)
    rows = np.flatnonzero((lattice.x.astype(np.int64) + 3 * lattice.y.astype(np.int64))
                          % stride[lattice.image] == 0)
    right = lookup.at(lattice.image[rows], lattice.x[rows] + 1, lattice.y[rows])
    rows, right = rows[right >= 0], right[right >= 0]
    distance = np.linalg.norm(np.asarray(position[right], np.float64)
                              - np.asarray(position[rows], np.float64), axis=1)
    image = lattice.image[rows]
    order = np.lexsort((distance, image))
    image, distance = image[order], distance[order]
    first = np.searchsorted(image, np.arange(lattice.sizes.size))
    last = np.searchsorted(image, np.arange(lattice.sizes.size), side="right")
    spacing = np.zeros(lattice.sizes.size)
    has = last > first
    spacing[has] = distance[(first[has] + last[has] - 1) // 2]
    return spacing


def lattice_step(lattice: TexelLattice, position: np.ndarray, radius: float,
                 lookup: RowMap | None = None) -> int:
    """The first step: the largest power of two up to MAX_STEP whose span, at the coarsest of
    the images' texel spacings, is at most STEP_RADII x `radius` (the surfel radius).
    `lookup`: as `texel_spacing`'s."""
    spacing = texel_spacing(lattice, position, lookup)
    spacing = spacing[spacing > 0]
    if spacing.size == 0 or radius <= 0:
        return 1
    span = STEP_RADII * radius / float(spacing.max()) * (1 + 1e-6)  # (float rounding)
    step = 1
    while step * 2 <= min(span, MAX_STEP):
        step *= 2
    return step


@dataclass(frozen=True)
class LatticeGather:
    """The result of `gather_on_lattice`.

    - `value`: float32 (R, K), every receiver's value.
    - `gathered`: bool (R,), the receivers gathered themselves (the rest are interpolated).
    - `step`: the first step in texels.
    """

    value: np.ndarray
    gathered: np.ndarray
    step: int

    def stats(self) -> dict[str, int]:
        """For the bake's stats: 'lattice_step', 'lattice_gathered' (receivers gathered)."""
        return {"lattice_step": self.step, "lattice_gathered": int(self.gathered.sum())}


def bake_lattice(lattice: TexelLattice | None, receivers: int, with_corners: bool,
                 adaptive: bool) -> TexelLattice | None:
    """The lattice a bake of `receivers` receivers uses: `lattice` checked (one texel per
    receiver, not with mesh corners), None when there is none or `adaptive` is off."""
    if lattice is None:
        return None
    if not isinstance(lattice, TexelLattice):
        raise ValueError(f"lattice: expected TexelLattice, got {type(lattice).__name__}")
    if lattice.count != receivers:
        raise ValueError(f"lattice: {lattice.count} texels for {receivers} receivers")
    if with_corners:
        raise ValueError("lattice and corners: a bake is of texels or of mesh corners")
    return lattice if adaptive else None


def gather_texels(lattice: TexelLattice, position: np.ndarray, normal: np.ndarray,
                  gather: Callable[[np.ndarray], np.ndarray], radius: float,
                  must_gather: np.ndarray | None = None,
                  progress: Callable[[float], None] | None = None) -> LatticeGather:
    """`gather_on_lattice` from the first step for surfels of `radius` (`lattice_step`)."""
    lookup = lattice.row_map()
    step = lattice_step(lattice, position, radius, lookup)
    return gather_on_lattice(lattice, position, normal, gather, step,
                             must_gather=must_gather, progress=progress, lookup=lookup)


def gather_on_lattice(lattice: TexelLattice, position: np.ndarray, normal: np.ndarray,
                      gather: Callable[[np.ndarray], np.ndarray], step: int,
                      tolerance: float = DEFAULT_TOLERANCE,
                      must_gather: np.ndarray | None = None,
                      progress: Callable[[float], None] | None = None,
                      lookup: RowMap | None = None) -> LatticeGather:
    """Every receiver's value of `gather(rows)` (int64 (n,) receiver rows, ascending -> float
    (n, K)), gathered on the lattice from `step` down and interpolated where smooth (module
    docstring). `position`, `normal`: float (R, 3) the receivers'. `must_gather`: bool (R,),
    receivers never interpolated nor used as samples (a block holding one refines).
    `progress(fraction)` after each level; `lookup`: as `texel_spacing`'s."""
    count = lattice.count
    lookup = lookup or lattice.row_map()
    value: np.ndarray | None = None
    gathered = np.zeros(count, bool)
    known = np.zeros(count, bool)
    asked = np.zeros(count, bool)
    floor = np.zeros(lattice.sizes.size)

    def fetch(rows: np.ndarray) -> None:
        nonlocal value
        asked[rows] = True
        asked[gathered] = False
        rows = np.flatnonzero(asked)
        asked[rows] = False
        if rows.size == 0:
            return
        got = np.asarray(gather(rows), np.float32)
        if value is None:
            value = np.zeros((count, got.shape[1]), np.float32)
        value[rows], gathered[rows], known[rows] = got, True, True

    pending = np.arange(count, dtype=np.int64)
    s = max(1, int(step))
    levels, level = max(1, s.bit_length()), 0
    while s > 1 and pending.size:
        blocks = _Blocks(lattice, lookup, pending, s)
        usable = blocks.complete.copy()
        if must_gather is not None:
            usable &= ~np.any(must_gather[np.maximum(blocks.samples, 0)], axis=1)
            usable &= np.bincount(blocks.of_texel, weights=must_gather[pending],
                                  minlength=usable.size) == 0
        fetch(blocks.samples[usable].ravel())
        if level == 0 and value is not None:
            # The dark floor of the tolerance, per image, from the first samples' light.
            g = np.flatnonzero(gathered)
            total = np.bincount(lattice.image[g], weights=value[g].mean(axis=1),
                                minlength=floor.size)
            floor = FLOOR_FRACTION * total / np.maximum(
                np.bincount(lattice.image[g], minlength=floor.size), 1)
        if value is not None and usable.any():
            done = np.flatnonzero(usable)
            rows = blocks.samples[done]
            usable[done] = (_near_linear(value[rows], tolerance, floor[blocks.image[done]])
                            & _one_piece(position[rows].astype(np.float64),
                                         normal[rows].astype(np.float64)))
            take = np.flatnonzero(usable[blocks.of_texel] & ~known[pending])
            for lo in range(0, take.size, INTERPOLATE_BATCH):
                blocks.interpolate(take[lo:lo + INTERPOLATE_BATCH], value)
            known[pending[take]] = True
        pending = pending[~known[pending]]
        s //= 2
        level += 1
        if progress is not None:
            progress(level / levels)
    if pending.size:
        fetch(pending)
    if value is None:
        value = np.zeros((count, 3), np.float32)
    if progress is not None:
        progress(1.0)
    return LatticeGather(value, gathered, max(1, int(step)))


class _Blocks:
    """The 2s x 2s blocks of one level that hold pending texels, each with its 3 x 3 samples
    s texels apart (rows, -1 where no receiver is; sample (i, j) at index 3 j + i)."""

    def __init__(self, lattice: TexelLattice, lookup: RowMap, pending: np.ndarray, s: int):
        self.s, self.pending = s, pending
        image = lattice.image[pending]
        x, y = lattice.x[pending].astype(np.int64), lattice.y[pending].astype(np.int64)
        span = 2 * s
        across = -(-lattice.sizes // span)  # blocks per image row
        offset = np.concatenate([[0], np.cumsum(across * across)])
        key = offset[image] + (y // span) * across[image] + x // span
        present = np.zeros(int(offset[-1]), bool)
        present[key] = True
        unique = np.flatnonzero(present)
        compact = np.zeros(present.size, np.int64)
        compact[unique] = np.arange(unique.size)
        self.of_texel = compact[key]
        self.image = np.searchsorted(offset, unique, side="right") - 1
        local = unique - offset[self.image]
        bx = (local % across[self.image]) * span
        by = (local // across[self.image]) * span
        i, j = np.arange(9) % 3, np.arange(9) // 3
        self.samples = lookup.at(np.repeat(self.image[:, None], 9, axis=1),
                                 bx[:, None] + i * s, by[:, None] + j * s)  # (blocks, 9)
        self.complete = np.all(self.samples >= 0, axis=1)
        self.x = (x % span).astype(np.int32)  # within the block
        self.y = (y % span).astype(np.int32)

    def interpolate(self, take: np.ndarray, value: np.ndarray) -> None:
        """value[rows of the pending texels `take`] = the bilinear blend of the four samples
        of their s x s cell."""
        s = self.s
        x, y = self.x[take], self.y[take]
        i0, j0 = x // s, y // s  # the cell: 0 or 1 each way
        at = self.of_texel[take] * 9 + (3 * j0 + i0)  # the cell's sample 00 in samples.ravel()
        flat = self.samples.ravel()
        fx = ((x - i0 * s).astype(np.float32) * np.float32(1.0 / s))[:, None]
        fy = ((y - j0 * s).astype(np.float32) * np.float32(1.0 / s))[:, None]
        v00, v10 = np.take(value, flat[at], axis=0), np.take(value, flat[at + 1], axis=0)
        v01, v11 = np.take(value, flat[at + 3], axis=0), np.take(value, flat[at + 4], axis=0)
        v00 += fx * (v10 - v00)
        v01 += fx * (v11 - v01)
        v00 += fy * (v01 - v00)
        value[self.pending[take]] = v00


def _near_linear(sample: np.ndarray, tolerance: float, floor: np.ndarray) -> np.ndarray:
    """bool (b,): the 3 x 3 samples (float (b, 9, K)) of each block bend by at most
    `tolerance` of their level (their mean, or `floor` (b,) where that is larger): every
    second difference along a row or a column (v0 - 2 v1 + v2), so a gradient interpolates
    and a jump, a kink or a bump at the samples refines."""
    v = sample.reshape(sample.shape[0], 3, 3, -1)  # (b, j, i, K)
    along_x = np.abs(v[:, :, 0] - 2 * v[:, :, 1] + v[:, :, 2]).max(axis=(1, 2))
    along_y = np.abs(v[:, 0] - 2 * v[:, 1] + v[:, 2]).max(axis=(1, 2))
    level = np.maximum(sample.mean(axis=(1, 2)), floor)
    return np.maximum(along_x, along_y) <= tolerance * level


def _one_piece(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """bool (b,): each block's 3 x 3 samples (positions, normals float (b, 9, 3)) lie on one
    smooth piece: every normal within NORMAL_COS of the center's (a crease refines), each
    row's and column's two steps alike in length (EDGE_RATIO) and bending by at most
    POSITION_TOLERANCE of the shorter (samples on two islands that happen to be neighbors
    in the image never mix)."""
    facing = np.einsum("bkj,bj->bk", n, n[:, 4]).min(axis=1) >= NORMAL_COS
    q = p.reshape(-1, 3, 3, 3)  # (b, j, i, xyz)
    ok = facing
    for first, middle, last in ((q[:, :, 0], q[:, :, 1], q[:, :, 2]),
                                (q[:, 0], q[:, 1], q[:, 2])):
        a = np.linalg.norm(middle - first, axis=2)  # (b, 3): three rows (or columns)
        b = np.linalg.norm(last - middle, axis=2)
        short = np.minimum(a, b)
        bend = np.linalg.norm(first - 2 * middle + last, axis=2)
        ok = ok & np.all((np.maximum(a, b) <= EDGE_RATIO * short) & (short > 0)
                         & (bend <= POSITION_TOLERANCE * short), axis=1)
    return ok
