"""Shading points for the vertex target, and the map back to mesh corners.

One receiver per distinct (vertex, corner normal, albedo) of a mesh: hard edges stay hard
(corners with different normals get their own receivers) and smooth meshes pay once per vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gather_rules import GEO_SAME_COS
from .scene import Receivers
from .validate import as_array as _as


@dataclass(frozen=True)
class VertexReceivers:
    """Receivers of one mesh plus the corner map.

    - `receivers`: `Receivers`, (R,) in receiver order.
    - `corner_receiver`: int32 (C,), receiver that gives the value of each mesh corner (loop).
    - `corners`: `ReceiverCorners` of the mesh (corner_receiver with each corner's own inset
      and face normal), for the split at contact (contact.py).
    """

    receivers: Receivers
    corner_receiver: np.ndarray
    corners: ReceiverCorners | None = None


@dataclass(frozen=True)
class ReceiverCorners:
    """The mesh corners (loops) that vertex receivers stand for, each with its own face.

    - `corner_receiver`: int32 (C,), the receiver of each corner.
    - `corner_inset`: float32 (C, 3), vector from the corner's vertex to its face's center.
    - `corner_face_normal`: float32 (C, 3), unit geometric normal of the corner's face (zero
      for a degenerate face).
    """

    corner_receiver: np.ndarray
    corner_inset: np.ndarray
    corner_face_normal: np.ndarray

    def __post_init__(self) -> None:
        cr = _as("ReceiverCorners.corner_receiver", self.corner_receiver, np.int32, (-1,))
        count = cr.shape[0]
        object.__setattr__(self, "corner_receiver", cr)
        object.__setattr__(self, "corner_inset", _as(
            "ReceiverCorners.corner_inset", self.corner_inset, np.float32, (count, 3)))
        object.__setattr__(self, "corner_face_normal", _as(
            "ReceiverCorners.corner_face_normal", self.corner_face_normal, np.float32,
            (count, 3)))

    @property
    def count(self) -> int:
        return int(self.corner_receiver.shape[0])

    def first_corners(self, receiver_count: int) -> np.ndarray:
        """int64 (receiver_count,): each receiver's first corner (-1 for one without)."""
        cr = self.corner_receiver.astype(np.int64)
        first = np.full(receiver_count, -1, np.int64)
        first[cr[::-1]] = np.arange(cr.shape[0])[::-1]
        return first

    @classmethod
    def concatenate(cls, parts: list[ReceiverCorners], receiver_counts: list[int]
                    ) -> ReceiverCorners:
        """The corners of several meshes whose receivers are concatenated in this order
        (`receiver_counts`: each part's receivers), receiver indices offset to match."""
        offsets = np.concatenate([[0], np.cumsum(receiver_counts)[:-1]]).astype(np.int64)
        return cls(np.concatenate([np.zeros(0, np.int32)] + [
                       p.corner_receiver + o for p, o in zip(parts, offsets)]).astype(np.int32),
                   np.concatenate([np.zeros((0, 3), np.float32)]
                                  + [p.corner_inset for p in parts]),
                   np.concatenate([np.zeros((0, 3), np.float32)]
                                  + [p.corner_face_normal for p in parts]))


def vertex_receivers(vertex_position, corner_vertex, corner_normal, corner_albedo,
                     corner_face_center=None, corner_face_normal=None,
                     normal_tolerance: float = 1e-4) -> VertexReceivers:
    """Deduplicate mesh corners into receivers.

    `vertex_position`: float (V, 3) world positions; `corner_vertex`: int (C,) vertex of each
    corner; `corner_normal`: float (C, 3) world unit normals; `corner_albedo`: float (C, 3);
    `corner_face_center`: optional float (C, 3), center of each corner's face; the receivers'
    `inset` points from the vertex toward the mean of those centers. `corner_face_normal`:
    optional float (C, 3), unit geometric normal of each corner's face: the inset is then
    lifted along the receiver's normal until it lies above every one of its faces' planes
    (`lift_above_faces`), so a smooth-shaded vertex moving toward the centers of faces that
    bend away (a sphere, a rounded box edge) stays outside the surface instead of sinking
    under it, where its own mesh would shadow it. Corners whose normals round to the same
    multiples of `normal_tolerance` (per component) share a receiver.
    """
    vp = _as("vertex_position", vertex_position, np.float32, (-1, 3))
    cv = _as("corner_vertex", corner_vertex, np.int64, (-1,))
    cn = _as("corner_normal", corner_normal, np.float32, (cv.shape[0], 3))
    ca = _as("corner_albedo", corner_albedo, np.float32, (cv.shape[0], 3))
    if cv.size and (cv.min() < 0 or cv.max() >= vp.shape[0]):
        raise ValueError("corner_vertex: index outside vertex_position")
    if not cv.size:
        empty = Receivers(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
        return VertexReceivers(empty, np.zeros(0, np.int32))
    qn = np.round(cn / normal_tolerance).astype(np.int64)
    qa = np.round(ca * 4096).astype(np.int64)
    geo = None
    if corner_face_normal is not None:
        fn = _as("corner_face_normal", corner_face_normal, np.float64, (cv.shape[0], 3))
        geo = geometric_normals(cn, fn)
    qg = np.zeros((cv.shape[0], 3), np.int64) if geo is None else np.round(
        geo / GEO_TOLERANCE).astype(np.int64)
    key = np.column_stack([cv, qn, qa, qg])
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # Average the normals of the corners that merged, so the result does not depend on order.
    normal = np.zeros((first.shape[0], 3), np.float64)
    np.add.at(normal, inverse, cn.astype(np.float64))
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(length > 0, normal / np.maximum(length, 1e-30), cn[first])
    inset = None
    if corner_face_center is not None:
        fc = _as("corner_face_center", corner_face_center, np.float64, (cv.shape[0], 3))
        toward = np.zeros((first.shape[0], 3), np.float64)
        np.add.at(toward, inverse, fc - vp[cv].astype(np.float64))
        inset = toward / np.bincount(inverse, minlength=first.shape[0])[:, None]
        if corner_face_normal is not None:
            inset = lift_above_faces(inset, normal, fn, inverse)
    rec = Receivers(position=vp[cv[first]], normal=normal, albedo=ca[first], inset=inset,
                    geometric_normal=None if geo is None else geo[first])
    corners = None
    if corner_face_center is not None and corner_face_normal is not None:
        corners = ReceiverCorners(inverse.astype(np.int32), fc - vp[cv].astype(np.float64), fn)
    return VertexReceivers(rec, inverse.astype(np.int32), corners)


INSET_FRACTION = 0.1
INSET_RADII = 2.0
"""A receiver moves INSET_FRACTION of the way toward its faces' center, but at most INSET_RADII
surfel radii: enough that a vertex on an edge sees the neighboring wall as the face just beside
it does (Cycles' value at the vertex is that limit), little enough to stay at the vertex."""


def inset_points(position: np.ndarray, inset: np.ndarray, max_distance: float) -> np.ndarray:
    """`position` (N, 3) moved along `inset` (N, 3) by min(INSET_FRACTION |inset|,
    `max_distance`). float32 (N, 3)."""
    inset = np.asarray(inset, np.float64)
    length = np.linalg.norm(inset, axis=1, keepdims=True)
    step = np.minimum(INSET_FRACTION * length, max_distance)
    moved = np.asarray(position, np.float64) + inset * (step / np.maximum(length, 1e-30))
    return moved.astype(np.float32)


def inset_receivers(receivers: Receivers, max_distance: float) -> np.ndarray:
    """Receiver positions moved along `receivers.inset` (`inset_points`). float32 (R, 3)."""
    return inset_points(receivers.position, receivers.inset, max_distance)


DIRECT_INSET_RADII = 0.01
"""Where a receiver's shading normal is its face's, its direct light is traced this many
surfel radii from its vertex, not at the gather's inset (INSET_RADII): Cycles traces it at the
vertex, and the longer inset carried the top corners of boxes that overlap other boxes into
them (the clutter room's flat boxes read 0 there where Cycles gives the top's full light;
interior_direct 0.75% -> 0.37%, clutter_direct 11.52% -> 10.86%, 2026-12-24; 0.05 -> 0.01
radii: a box's top corner 0.4 mm beside a taller box was still traced inside it,
interior_direct 0.37% -> 0.17%, clutter_direct 9.85% -> 9.36%; 0.002: the same).

At a smooth-shaded edge (a geometric normal of its own, `Receivers.geometric_normal`) the vertex
is where two limits meet. Traced at the vertex, a lamp behind the corner's face but in front of
its leaning shading normal shines over the edge (the ray leaves above the neighbouring face);
traced just inside the face (the gather's inset), the box's own mesh shadows it. Cycles at the
vertex gives either as its float rounding goes (two corners of one vertex, one normal: 0.97
and 0.17; the clutter room's top edges lit at 84% of such corners, the hard-surface room's
box at one side of two), so such a receiver gets the mean of the two limits
(`direct_light_points`): clutter_direct 9.36% -> 5.55%, hard_direct 1.90% -> 2.04%; near the
vertex alone 5.76% / 3.83%, the inset alone 9.36% / 1.90% (2026-12-24). Where the inset lies
inside another object (a box overlapping this one) only the vertex counts (clutter_direct
10.86% -> 9.85%)."""


def smooth_edges(receivers: Receivers) -> np.ndarray:
    """bool (R,): receivers with a geometric normal of their own (a smooth-shaded edge), as
    the gather's pixel mask tests it (raster.h raster_integrate)."""
    return np.einsum("ij,ij->i", receivers.geometric_normal, receivers.normal) <= GEO_SAME_COS


def direct_light_points(receivers: Receivers, inset_position: np.ndarray, radius: float,
                        buried: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where the receivers' direct light is traced (DIRECT_INSET_RADII): (points float32
    (R + E, 3), edge int64 (E,)). Every receiver near its vertex first; then the E receivers
    at smooth-shaded edges whose `inset_position` differs from that point and does not lie
    `buried` (bool (R,), inside another object) once more at `inset_position`.
    `mean_direct_light` folds the traced values back to one per receiver. `radius`: the surfel
    radius."""
    near = inset_receivers(receivers, DIRECT_INSET_RADII * radius)
    inset_position = np.asarray(inset_position, np.float32)
    twice = smooth_edges(receivers) & np.any(inset_position != near, axis=1)
    if buried is not None:
        twice &= ~buried
    edge = np.flatnonzero(twice)
    return np.concatenate([near, inset_position[edge]]).astype(np.float32), edge


def mean_direct_light(traced: np.ndarray, edge: np.ndarray) -> np.ndarray:
    """The direct light per receiver from `direct_light_points`' traces: `traced` float (R + E,
    K), the E edge receivers' two values averaged. float32 (R, K)."""
    count = traced.shape[0] - edge.shape[0]
    value = np.array(traced[:count], np.float32)
    value[edge] = 0.5 * (value[edge] + traced[count:])
    return value


GEO_SPLIT_COS = float(np.cos(np.radians(20.0)))
"""A corner whose face normal is more than 20 degrees from its shading normal keeps it as its
geometric normal (a smooth-shaded box edge: the corners of the top and of the side differ, as
in Cycles); closer ones use the shading normal, so curved smooth meshes still share one
receiver per vertex."""
GEO_TOLERANCE = 1e-3
FACE_NORMAL_MIN_SQUARED = 0.25
"""A face normal of squared length at most this is none (a degenerate face): the corner keeps
its shading normal (`geometric_normals`)."""


def geometric_normals(corner_normal: np.ndarray, corner_face_normal: np.ndarray) -> np.ndarray:
    """Per corner, the normal whose plane bounds the light it receives: the face normal where
    it differs from the shading normal by more than GEO_SPLIT_COS, else the shading normal.
    float32 (C, 3)."""
    cn = np.asarray(corner_normal, np.float64)
    fn = np.asarray(corner_face_normal, np.float64)
    # A degenerate face (no normal) keeps the shading normal.
    apart = (np.einsum("ij,ij->i", cn, fn) < GEO_SPLIT_COS) & (
        np.einsum("ij,ij->i", fn, fn) > FACE_NORMAL_MIN_SQUARED)
    return np.where(apart[:, None], fn, cn).astype(np.float32)


LIFT_MARGIN = 1e-3
"""Extra lift, as a fraction of the inset's length: the moved point stays strictly above."""


def lift_above_faces(inset: np.ndarray, normal: np.ndarray, corner_face_normal: np.ndarray,
                     corner_receiver: np.ndarray) -> np.ndarray:
    """`inset` (R, 3) plus the least multiple of `normal` (R, 3) that puts the moved point
    above the plane of each of the receiver's faces (`corner_receiver` (C,): the receiver of
    each corner). Every face of a corner contains the vertex, so a displacement d is above
    face f when n_f . d >= 0; the lift is max_f(-n_f . inset / n_f . normal) (faces seen
    edge-on from the normal are skipped), which scales with the inset, so any fraction of the
    lifted inset stays above too. float64."""
    fn = np.asarray(corner_face_normal, np.float64)
    n = np.asarray(normal, np.float64)
    facing = np.einsum("ij,ij->i", fn, n[corner_receiver])
    below = -np.einsum("ij,ij->i", fn, inset[corner_receiver])
    need = np.where(facing > 1e-3, below / np.maximum(facing, 1e-3), 0.0)
    lift = np.zeros(inset.shape[0])
    np.maximum.at(lift, corner_receiver, need)
    length = np.linalg.norm(inset, axis=1)
    lift = np.where(lift > 0, lift + LIFT_MARGIN * length, 0.0)
    return inset + lift[:, None] * n


def point_domain_mean(corner_values, corner_vertex, vertex_count: int) -> np.ndarray:
    """Mean of the corner values at each vertex (Cycles' POINT domain). float32 (V, K)."""
    values = np.asarray(corner_values, np.float64)
    cv = np.asarray(corner_vertex, np.int64)
    total = np.zeros((vertex_count,) + values.shape[1:], np.float64)
    np.add.at(total, cv, values)
    count = np.bincount(cv, minlength=vertex_count).astype(np.float64)
    shape = (-1,) + (1,) * (values.ndim - 1)
    return (total / np.maximum(count, 1).reshape(shape)).astype(np.float32)
