"""Closed shells: which surfels and receivers lie inside one, and what light leaves it.

How it works
------------
A point whose cosine-distributed rays nearly all meet the back of a surface first (the floor
under a box standing on it, the inside of a closed box) is inside a closed shell
(`back_face_fraction`, direct.py). The raster cube of a receiver there would see the room
through small coverage gaps of the shell, and a lit surfel there (a lamp sealed in a box)
would leak its light out through clusters that mix it with the outside; `enclosure_scale`
turns the fraction into a weight that silences both, from ENCLOSED_FROM to fully enclosed.

Light arriving and light leaving differ in two ways. An emitter's back shines (Cycles'
emission is two-sided), so for receivers it counts as a front: the wall behind a light panel
is lit. For the light surfels send out it is a back: the panel is a lid over that wall, 1 cm
away, closer than the raster cube can resolve, and the wall showed through it. And the
leaving light's weight reaches 0 sooner (LEAVING_ENCLOSED_FROM, LEAVING_ENCLOSED_AT).

Surfels that straddle a shell's boundary (a floor piece half under a box) are judged by
their visible part: when the piece's center is enclosed, nine more points of the piece are
tested (STRADDLE_POINTS: the three near its corners first, the other six only when one of
those is open), and the surfel takes the openness of its most open point, the
direct light of its open points and the emission seen at their centroid (`StraddlingSurfels`,
`open_centroids`). Seen from outside, only the outside part of such a piece is visible, and
it is lit: a box's bottom edge then sees a lit floor beside it, as in Cycles, instead of dark
pieces whose centers happen to lie under the box.

Surfels closed at every point (`StraddlingSurfels.buried`: a wall's end inside the next wall,
the floor under a cupboard, a slab's edge inside the outer wall) are left out of the light
bake's tree altogether. Silenced, they still covered: where two overlapping objects meet in a
concave junction, the buried pieces of each lie just behind the other's visible face, join its
front layer in the raster cube and add dark coverage there. Only points inside the same
object could see them, and the light bake zeroes those (the enclosure stage). The AO bake
keeps them: it has no enclosure stage, and its receivers under a box are occluded by them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .bvh import TriangleBVH
from .cl_runtime import Runtime
from .direct import BACK_FACE_SAMPLES, back_face_fraction
from .receivers import inset_points
from .scene import Receivers, SceneArrays
from .surfels import Surfels

ENCLOSED_FROM = 0.9
"""Back-face fraction above which a point counts as (partly) enclosed: see enclosure_scale."""

LEAVING_ENCLOSED_FROM = 1.0 - 4 / BACK_FACE_SAMPLES
LEAVING_ENCLOSED_AT = 1.0 - 1 / BACK_FACE_SAMPLES
"""The same ramp for the light surfels send out (StraddlingSurfels), ending earlier: from 28
back hits in 32 to 31, where it is 0. Such light escapes only through the open share of the
surfel's hemisphere, and what hides the rest may lie so close (a light panel 1 cm before a
wall) that the raster cube cannot resolve it; with the receivers' ramp one open ray in 32 let
a surfel behind a panel keep 31% of its light. Measured on the interior at 1 bounce: 4.64% ->
4.47% (a ramp from 50% of back hits: 4.34%, but every open surfel then traces 17 rays instead
of 5: the Cornell box's bake 2.5 -> 4.1 s on 2 cores)."""


def max_open_rays(enclosed_from: float) -> int:
    """Rays that may miss back faces before a point is certainly below `enclosed_from`."""
    return int(np.floor(BACK_FACE_SAMPLES * (1.0 - enclosed_from))) + 1


ENCLOSURE_MAX_OPEN = max_open_rays(ENCLOSED_FROM)


def _straddle_points() -> np.ndarray:
    """Barycentric points of a piece tested when its center is enclosed: halfway between the
    center and each corner, near each corner (90% of the way) and near each edge's middle.
    The outer ones matter: a floor piece whose center and inner points lie under a box may
    still reach out beside it, where it is lit, and drawn black there it darkened the box's
    bottom edge in its neighborhood (0.3 of Cycles at a vertex beside it)."""
    center = np.full(3, 1 / 3)
    corners = np.eye(3)
    mids = (np.ones((3, 3)) - np.eye(3)) / 2
    return np.concatenate([center + 0.5 * (corners - center), center + 0.9 * (corners - center),
                           center + 0.9 * (mids - center)])


STRADDLE_POINTS = _straddle_points()
STRADDLE_COUNT = STRADDLE_POINTS.shape[0]
STRADDLE_CORNERS = np.arange(3, 6)
STRADDLE_INNER = np.setdiff1d(np.arange(STRADDLE_COUNT), STRADDLE_CORNERS)
"""Rows of STRADDLE_POINTS: the three near the corners (tested first) and the others."""


def enclosure_scale(back_fraction, enclosed_from: float = ENCLOSED_FROM,
                    enclosed_at: float = 1.0) -> np.ndarray:
    """Weight of the light at points whose rays meet back faces first with the given
    fraction: 1 up to `enclosed_from`, falling linearly to 0 at `enclosed_at` (1: fully
    enclosed). float32, the shape of `back_fraction`."""
    f = np.asarray(back_fraction, np.float32)
    return np.clip((enclosed_at - f) / (enclosed_at - enclosed_from), 0.0, 1.0
                   ).astype(np.float32)


def open_scale(rt: Runtime, scene: SceneArrays, position, normal, bvh: TriangleBVH | None,
               cancel: Callable[[], bool] | None = None, *,
               emitters_two_sided: bool = True,
               enclosed_from: float = ENCLOSED_FROM, enclosed_at: float = 1.0) -> np.ndarray:
    """enclosure_scale of the points' back-face fractions. float32 (N,).
    `emitters_two_sided` as in `back_face_fraction`: True for light arriving at the points,
    False for light leaving them."""
    fraction = back_face_fraction(rt, scene, position, normal, bvh=bvh, cancel=cancel,
                                  max_open=max_open_rays(enclosed_from),
                                  emitters_two_sided=emitters_two_sided)
    return enclosure_scale(fraction, enclosed_from, enclosed_at)


BURIED_BELOW = 0.5
"""A receiver's gather position less open than this is buried (`open_receivers`)."""


def open_receivers(rt: Runtime, scene: SceneArrays, receivers: Receivers, position,
                   near_distance: float, bvh: TriangleBVH | None,
                   cancel: Callable[[], bool] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where the receivers gather and how open that is: (position float32 (R, 3), open
    float32 (R,), `open_scale`). A receiver whose `position` (its inset) is buried, inside
    another object, while the point `near_distance` from its vertex is open gathers there:
    Cycles evaluates the corner at its vertex, and a box's corner 0.9 mm beside the box
    overlapping it had its inset inside that box, where it read 0 (Cycles 0.24-0.43)."""
    position = np.array(position, np.float32)
    normal = receivers.geometric_normal
    opened = open_scale(rt, scene, position, normal, bvh, cancel)
    buried = np.flatnonzero(opened < BURIED_BELOW)
    if buried.size:
        near = inset_points(receivers.position[buried], receivers.inset[buried], near_distance)
        near_open = open_scale(rt, scene, near, normal[buried], bvh, cancel)
        moved = near_open >= BURIED_BELOW
        position[buried[moved]] = near[moved]
        opened[buried[moved]] = near_open[moved]
    return position, opened


@dataclass(frozen=True)
class StraddlingSurfels:
    """Surfels whose center is enclosed but some of whose piece may not be.

    - `open`: float32 (S,), each surfel's openness: its center's, raised to its most open
      point's for the straddling ones.
    - `rows`: int64 (K,), the surfels whose center is enclosed and that stand for one piece.
    - `points`: float32 (K, Q, 3), their Q = STRADDLE_COUNT STRADDLE_POINTS in world space.
    - `point_open`: float32 (K, Q), the points' openness.
    """

    open: np.ndarray
    rows: np.ndarray
    points: np.ndarray
    point_open: np.ndarray

    @classmethod
    def find(cls, rt: Runtime, scene: SceneArrays, surfels: Surfels, bvh: TriangleBVH | None,
             cancel: Callable[[], bool] | None = None) -> StraddlingSurfels:
        center = open_scale(rt, scene, surfels.position, surfels.normal, bvh, cancel,
                            emitters_two_sided=False, enclosed_from=LEAVING_ENCLOSED_FROM,
                            enclosed_at=LEAVING_ENCLOSED_AT)
        rows = np.flatnonzero((center < 1.0) & surfels.is_piece)
        if rows.size == 0:
            return cls(center, rows, np.zeros((0, STRADDLE_COUNT, 3), np.float32),
                       np.zeros((0, STRADDLE_COUNT), np.float32))
        points = np.einsum("qc,kcx->kqx", STRADDLE_POINTS,
                           surfels.piece[rows].astype(np.float64)).astype(np.float32)
        normal = surfels.normal[rows]

        def openness(k: np.ndarray, q: np.ndarray) -> np.ndarray:
            """Openness of points q (STRADDLE_POINTS rows) of the pieces k (rows of rows)."""
            return open_scale(rt, scene, points[k][:, q].reshape(-1, 3),
                              np.repeat(normal[k], q.size, axis=0), bvh, cancel,
                              emitters_two_sided=False, enclosed_from=LEAVING_ENCLOSED_FROM,
                              enclosed_at=LEAVING_ENCLOSED_AT).reshape(k.size, q.size)

        # Corners first: a piece whose corners are all enclosed lies inside the shell's
        # footprint where that is convex (a box on a floor), so its other points are tested
        # only when a corner is open.
        point_open = np.zeros((rows.size, STRADDLE_COUNT), np.float32)
        every = np.arange(rows.size)
        point_open[:, STRADDLE_CORNERS] = openness(every, STRADDLE_CORNERS)
        edge = np.flatnonzero(point_open[:, STRADDLE_CORNERS].max(axis=1) > 0)
        if edge.size:
            point_open[np.ix_(edge, STRADDLE_INNER)] = openness(edge, STRADDLE_INNER)
        center[rows] = np.maximum(center[rows], point_open.max(axis=1))
        return cls(center, rows, points, point_open)

    @property
    def buried(self) -> np.ndarray:
        """bool (S,): surfels closed at every point tested (openness 0): wholly inside a
        closed object, where only points inside it could see them."""
        return self.open <= 0.0

    def subset(self, keep: np.ndarray) -> StraddlingSurfels:
        """The same for `surfels.subset(keep)` (bool (S,))."""
        index = np.cumsum(keep) - 1
        kept = keep[self.rows]
        return StraddlingSurfels(self.open[keep], index[self.rows[kept]], self.points[kept],
                                 self.point_open[kept])

    def center_open(self) -> np.ndarray:
        """float32 (S,): each surfel's openness at its center (0 for the straddling ones, whose
        centers are enclosed: their later bounces were gathered there, in the dark)."""
        out = self.open.copy()
        out[self.rows] = 0.0
        return out

    def _open_part(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The straddling surfels with an open point (int64 (M,)), their points (float32
        (M, Q, 3)) and the points' openness (float32 (M, Q))."""
        keep = self.point_open.sum(axis=1) > 0
        return self.rows[keep], self.points[keep], self.point_open[keep]

    def direct(self, direct_at_center: np.ndarray, direct_at: Callable[[np.ndarray,
               np.ndarray], np.ndarray], normal: np.ndarray) -> np.ndarray:
        """Direct light per surfel (float32 (S, 3)): at the center, except for straddling
        surfels with an open point, which take the openness-weighted mean over their open
        points. `direct_at(points (M, 3), normals (M, 3))` computes direct light; it is called
        at the open points only (closed ones weigh nothing)."""
        out = np.array(direct_at_center, np.float32, copy=True)
        rows, points, weight = self._open_part()
        if rows.size == 0:
            return out
        is_open = weight > 0
        at = np.zeros(points.shape, np.float32)
        at[is_open] = direct_at(points[is_open],
                                np.repeat(normal[rows][:, None], STRADDLE_COUNT,
                                          axis=1)[is_open])
        out[rows] = (at * weight[..., None]).sum(axis=1) / weight.sum(axis=1)[:, None]
        return out

    def open_centroids(self) -> tuple[np.ndarray, np.ndarray]:
        """The straddling surfels with an open point, int64 (M,), and the openness-weighted
        centroid of their open points, float32 (M, 3): where a costly quantity (the emission
        a surfel sees: a gather) is evaluated once for the open part, close enough to the
        mean over its points. The caller gathers these with its other points in one launch
        (small gathers cost a GPU as much as large ones)."""
        rows, points, weight = self._open_part()
        centroid = (points * weight[..., None]).sum(axis=1) / np.maximum(
            weight.sum(axis=1), 1e-30)[:, None]
        return rows, centroid.astype(np.float32)
