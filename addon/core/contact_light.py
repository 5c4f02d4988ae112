"""Light at a contact line: what a vertex standing on another surface sees below its plane.

How it works
------------
A box standing on a floor has vertices on the floor: the bottom corners of its side faces.
Cycles bakes such a corner at its vertex, and from there every direction below the floor's
plane meets the floor at once, at the box's foot: half of the corner's hemisphere shows the
floor's radiance right at the box's edge, where a lamp may light it fully, half (its disk half
hidden by the box) or not at all (in the box's shadow). The receiver pbgi gathers at lies up
to two surfel radii up the face (receivers.py), and the floor's surfels are as wide: it saw
their mean over a strip in front of the box. Measured on a box under a spot (indirect light,
one bounce): the bottom corners on its shadowed side Cycles 0.00, pbgi 0.12; on the side where
the box hides half of the lamp Cycles 0.30, pbgi 0.53.

So each corner of a vertex receiver casts FOOT_SAMPLES short rays over its face's hemisphere
from its contact test point (contact.py, a twentieth of a surfel radius toward its face's
center). The nearest surface they meet on its front whose plane passes through the vertex is
the surface the vertex stands on (a floor under a box, another box under a stacked one, the
floor at a wall's foot), if the surface goes on around the vertex: rays from three points half
a radius out on its plane meet that plane first (a ground vertex at a house's corner lies on a
wall's plane, but half of the directions below that plane pass the corner). A receiver all of
whose corners stand on one plane (`Feet`) gathers with that plane as its mask: pixels below it
are dropped, as pixels below a face's own plane are (raster.h raster_integrate). It adds the
surface's radiance at the foot times the cosine-weighted share of the dropped pixels: the
albedo of the nearest surfels with open centers times the direct light traced at three feet
(points a fiftieth of a radius from the vertex on the surface, out of the receiver's face and
turned 60 degrees either way), plus those surfels' mean light of the later bounces and their
gathered emission (`foot_light`). A vertex hovering up to HOVER_RADII (a surfel radius) over
a surface's front (a bevelled box's bottom ring, 7 mm over the floor) is treated alike, its
feet on the plane where directions about its normal meet it: it looks into the shade under
the bevel, which one floor surfel, lit at its center, stood for. docs/design.md section 8
has the measurements.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .bvh import TriangleBVH
from .cl_runtime import Runtime
from .contact import corner_points
from .direct import shadow_epsilon, touching_triangle
from .frame import tangent_frame, unit_vectors
from .gather_rules import GEO_SAME_COS
from .raster_cube import pixel_directions, pixel_weights
from .receivers import ReceiverCorners
from .scene import Receivers, SceneArrays
from .surfels import Surfels

FOOT_SAMPLES = 8
"""Rays per corner looking for the surface its vertex stands on."""
FOOT_REACH = 1.0
"""... within this many surfel radii of the corner's test point (HOVER_RADII's reach)."""
FOOT_PLANE_TOL = 0.01
"""The surface's plane passes this close (surfel radii) to the vertex: it stands on it."""
HOVER_RADII = 1.0
"""A vertex up to this many surfel radii over a surface's front hovers over it: it sees that
surface below its plane too, over a disk a few heights wide (a bevelled box's bottom ring,
7 mm over the floor, looking down into the shade under the bevel; half a radius missed it
with the High preset's smaller surfels) ..."""
HOVER_SPREAD = np.radians([-30.0, 0.0, 30.0])
HOVER_MAX = np.radians(78.0)
"""... its feet: where directions HOVER_SPREAD about its normal's tilt from straight down (at
most HOVER_MAX) meet the plane, out of its face."""
FOOT_STEP = 0.02
"""The feet: this many surfel radii from the vertex, on the surface, ..."""
FOOT_ANGLES = np.radians([-60.0, 0.0, 60.0])
"""... out of the receiver's face and turned by these angles about the surface's normal: the
surface's light at the vertex differs by direction where the vertex is a corner of the
receiver's object (at a box's corner the floor in front of one side lies in its shadow, the
floor past the corner may not), and the dropped pixels see it from every side."""
PROBE_STEP = 0.5
PROBE_LIFT = 0.01
PROBE_REACH = 0.05
"""The surface goes on around the vertex: from points PROBE_STEP radii from the vertex in the
feet's directions, PROBE_LIFT radii in front of the plane (or 4 ray offsets, if more), rays
toward it meet it first (a triangle on that plane), within twice that plus PROBE_REACH radii.
The points lie farther out than they lie in front, so the rays meet the plane before the face
of the receiver's own object beside them."""
OPEN_SURFEL = 0.5
UNDER_SURFELS = 8
"""The surfels under a foot: the UNDER_SURFELS nearest at least OPEN_SURFEL open at their
centers (enclosure.py); their mean albedo and later bounces stand for the foot's."""
SAME_PLANE_COS = 0.999
"""Corners of a receiver stand on one plane when their planes' normals agree this closely."""


@dataclass(frozen=True)
class Feet:
    """Vertex receivers that stand on another surface, and where.

    - `receiver`: int64 (F,), the receivers.
    - `plane_normal`: float32 (F, 3), unit normal of the surface stood on, facing the receiver.
    - `point`: float32 (F, K, 3), the feet: on that surface, just out of the receiver's face,
      K = len(FOOT_ANGLES) of them around the vertex (a hovering vertex's: out along its
      view, HOVER_SPREAD).
    - `triangle`: int64 (F,), the scene triangle stood on.
    - `below`: float32 (F,), the cosine-weighted share (of pi) of the receiver's raster-cube
      pixels that lie below the plane (and above its face's own plane), which the gather drops.
    - `out`: float32 (F, 3), the unit direction on that surface from the vertex out of the
      receiver's face (the middle foot's): the side of the surface the feet stand on.
    """

    receiver: np.ndarray
    plane_normal: np.ndarray
    point: np.ndarray
    triangle: np.ndarray
    below: np.ndarray
    out: np.ndarray

    @property
    def count(self) -> int:
        return int(self.receiver.shape[0])

    @classmethod
    def none(cls) -> Feet:
        return cls(np.zeros(0, np.int64), np.zeros((0, 3), np.float32),
                   np.zeros((0, FOOT_ANGLES.size, 3), np.float32), np.zeros(0, np.int64),
                   np.zeros(0, np.float32), np.zeros((0, 3), np.float32))


def _planes(scene: SceneArrays, triangle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The planes of scene triangles (int (N,), -1 as 0): unit normals (e1 x e2, the side a
    front hit comes from) and a point on each, float64 (N, 3) both."""
    v = scene.triangle_vertices[np.maximum(triangle, 0)].astype(np.float64)
    return unit_vectors(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])), v[:, 0]


def find_feet(rt: Runtime, scene: SceneArrays, receivers: Receivers, corners: ReceiverCorners,
              *, step: float, radius: float, res: int, bvh: TriangleBVH | None = None,
              cancel: Callable[[], bool] | None = None) -> Feet:
    """The receivers standing on another surface (see the module docstring). `step`: how far
    a corner's test point lies from its vertex at most (contact.py); `radius`: the surfel
    radius; `res`: the raster resolution (the dropped pixels' share depends on it)."""
    if corners.count == 0:
        return Feet.none()
    cr = corners.corner_receiver.astype(np.int64)
    face_normal = corners.corner_face_normal.astype(np.float64)
    usable = np.flatnonzero(np.linalg.norm(face_normal, axis=1) > 0.5)
    if usable.size == 0:
        return Feet.none()
    points = corner_points(receivers, corners, step)
    hit, _ = touching_triangle(rt, scene, points[usable], face_normal[usable],
                               samples=FOOT_SAMPLES, reach=FOOT_REACH * radius, bvh=bvh,
                               cancel=cancel)
    tri = np.full(corners.count, -1, np.int64)
    tri[usable] = hit
    ok = tri >= 0
    plane_n, plane_p = _planes(scene, tri)
    vertex = receivers.position[cr].astype(np.float64)
    offset = np.einsum("ij,ij->i", plane_n, vertex - plane_p)
    facing = np.einsum("ij,ij->i", plane_n, face_normal)
    # On the plane, or hovering a little over its front (HOVER_RADII); neither the face's
    # own plane nor one facing it (contact.py's case).
    near = (np.abs(offset) <= FOOT_PLANE_TOL * radius) | (
        (offset > 0) & (offset <= HOVER_RADII * radius))
    ok &= near & (np.abs(facing) < SAME_PLANE_COS)
    # A receiver stands on a plane when every corner of it does, on the same one.
    first = corners.first_corners(receivers.count)
    lead = first[cr]
    agree = ok & ok[lead] & (np.einsum("ij,ij->i", plane_n, plane_n[lead]) > SAME_PLANE_COS)
    total = np.bincount(cr, minlength=receivers.count)
    standing = np.flatnonzero((np.bincount(cr, weights=agree, minlength=receivers.count)
                               == total) & (total > 0))
    if standing.size == 0:
        return Feet.none()
    corner = first[standing]
    n_s = plane_n[corner]
    g = receivers.geometric_normal[standing].astype(np.float64)
    out = unit_vectors(g - np.einsum("ij,ij->i", g, n_s)[:, None] * n_s)
    side = np.cross(n_s, out)
    turned = (np.cos(FOOT_ANGLES)[None, :, None] * out[:, None]
              + np.sin(FOOT_ANGLES)[None, :, None] * side[:, None])
    # The vertex's foot on the plane, and its height over it (0 when it stands on it).
    height = np.maximum(offset[corner], 0.0)
    height = np.where(height <= FOOT_PLANE_TOL * radius, 0.0, height)
    vertex = (receivers.position[standing].astype(np.float64)
              - height[:, None] * n_s)[:, None]
    # The surface must go on around the vertex where the dropped pixels look: at a house's
    # corner the ground's vertex lies on the plane of a wall, but half of the directions
    # below that plane pass the corner, not the wall.
    k = FOOT_ANGLES.size
    probe = vertex + PROBE_STEP * radius * turned
    # In front of the plane by more than the rays' origin offset (direct.py ray_origins).
    lift = max(PROBE_LIFT * radius, 4 * shadow_epsilon(scene, probe.reshape(-1, 3)))
    probe = probe + lift * n_s[:, None]
    probe_n = np.repeat(-n_s, k, axis=0)
    hit, _ = touching_triangle(rt, scene, probe.reshape(-1, 3), probe_n, samples=FOOT_SAMPLES,
                               reach=2 * lift + PROBE_REACH * radius, bvh=bvh, cancel=cancel)
    pn, pp = _planes(scene, hit)
    same = ((hit >= 0) & (np.einsum("ij,ij->i", pn, -probe_n) > SAME_PLANE_COS)
            & (np.abs(np.einsum("ij,ij->i", pn, vertex.repeat(k, axis=0).reshape(-1, 3)
                                - pp)) <= FOOT_PLANE_TOL * radius))
    around = same.reshape(-1, k).all(axis=1)
    standing, corner, n_s, g, turned, out, vertex, height = (
        a[around] for a in (standing, corner, n_s, g, turned, out, vertex, height))
    point = vertex + FOOT_STEP * radius * turned
    # A hovering vertex sees the surface over a disk a few heights wide: its feet go out
    # along the view, where directions about its normal meet the plane.
    hover = height > 0
    if np.any(hover):
        nrm = unit_vectors(receivers.normal[standing[hover]].astype(np.float64))
        tilt = np.arccos(np.clip(-np.einsum("ij,ij->i", nrm, n_s[hover]), -1.0, 1.0))
        theta = np.clip(tilt[:, None] + HOVER_SPREAD[None, :], 0.0, HOVER_MAX)
        reach = height[hover, None] * np.tan(theta)
        point[hover] = (vertex[hover]
                        + (FOOT_STEP * radius + reach[:, :, None]) * out[hover, None])
    return Feet(standing, n_s.astype(np.float32), point.astype(np.float32), tri[corner],
                dropped_share(receivers.normal[standing], g, n_s, res), out.astype(np.float32))


def dropped_share(normal: np.ndarray, geometric: np.ndarray, plane_normal: np.ndarray,
                  res: int) -> np.ndarray:
    """float32 (F,): the cosine-weighted share (of pi) of the raster-cube pixels (frames of the
    shading `normal`s) whose centers lie below the planes of `plane_normal` but above those of
    `geometric` where that differs from the shading normal: the pixels a gather masked by the
    plane drops that the face's own mask keeps (raster.h raster_integrate's test, in float32)."""
    n = unit_vectors(np.asarray(normal, np.float32)).astype(np.float32)
    t, b = tangent_frame(n)
    local = pixel_directions(res).astype(np.float32)
    world = (local[None, :, 0, None] * t[:, None] + local[None, :, 1, None] * b[:, None]
             + local[None, :, 2, None] * n[:, None])
    below = np.einsum("fpk,fk->fp", world, np.asarray(plane_normal, np.float32)) <= 0
    g = np.asarray(geometric, np.float32)
    own_mask = np.einsum("ij,ij->i", g, n) < GEO_SAME_COS
    above_face = np.einsum("fpk,fk->fp", world, g) > 0
    below &= ~own_mask[:, None] | above_face
    return (below @ pixel_weights(res) / np.pi).astype(np.float32)


def surfels_under(surfels: Surfels, triangle: np.ndarray, point: np.ndarray,
                  plane_normal: np.ndarray, usable: np.ndarray, count: int,
                  out: np.ndarray) -> np.ndarray:
    """int64 (F, count): for each point on scene `triangle`, the `count` nearest of the
    `usable` (bool (S,)) surfels standing for that triangle, nearest first, the last repeated
    where it has fewer; where none does (surfels merged from small triangles keep one
    triangle's index), the nearest usable ones on the triangle's plane (`plane_normal`
    (F, 3): facing the same way, within their radius of it), else of all. Only surfels on the
    side `out` (F, 3) of the point, where there are any: a shelf 4 cm thick standing
    against a wall has its foot on the wall just above it, and the nearest wall surfels were
    those under the shelf, in its shade (its back edge read 0.98 where Cycles gives 1.39).
    Emitters' backward twins are never chosen."""
    usable = usable if surfels.twin is None else usable & ~surfels.twin
    own = np.flatnonzero(usable)
    if own.size == 0:
        own = np.arange(surfels.count)
    order = own[np.argsort(surfels.triangle[own], kind="stable")]
    sorted_tri = surfels.triangle[order]
    lo = np.searchsorted(sorted_tri, triangle, "left")
    hi = np.searchsorted(sorted_tri, triangle, "right")
    pos = surfels.position.astype(np.float64)

    def ahead(i: int, cand: np.ndarray) -> np.ndarray:
        return (pos[cand] - point[i]) @ out[i].astype(np.float64) >= 0.0

    def nearest(cand: np.ndarray, d2: np.ndarray) -> np.ndarray:
        rank = cand[np.argsort(d2, kind="stable")[:count]]
        return np.concatenate([rank, np.repeat(rank[-1:], count - rank.size)])

    chosen = np.full((triangle.shape[0], count), -1, np.int64)
    for i in np.flatnonzero(hi > lo):
        cand = order[lo[i]:hi[i]]
        cand = cand[ahead(i, cand)]  # none there: the plane's, below
        if cand.size:
            chosen[i] = nearest(cand, ((pos[cand] - point[i]) ** 2).sum(axis=1))
    rest = np.flatnonzero(chosen[:, 0] < 0)
    normal = surfels.normal[own].astype(np.float64)
    radius = surfels.radius[own].astype(np.float64)
    for s in range(0, rest.size, 256):
        rows = rest[s:s + 256]
        offset = pos[None, own] - point[rows, None].astype(np.float64)
        n = plane_normal[rows].astype(np.float64)
        on_plane = ((np.einsum("fsk,fk->fs", offset, n) ** 2 <= radius[None] ** 2)
                    & (normal @ n.T > 0.9).T)
        d2 = (offset ** 2).sum(axis=2)
        for i, row, keep in zip(rows, d2, on_plane):
            front = keep & ahead(i, own)
            keep = front if front.any() else keep
            chosen[i] = nearest(own[keep], row[keep]) if keep.any() else nearest(own, row)
    return chosen


def foot_light(feet: Feet, surfels: Surfels, direct_at: Callable[[np.ndarray, np.ndarray],
               np.ndarray], later_bounces: np.ndarray, surfel_open: np.ndarray,
               emission_seen: np.ndarray) -> np.ndarray:
    """float32 (F, 3): what each receiver of `feet` sees below the plane it stands on, in the
    gather's units: the surface's radiance at the foot (the mean albedo of the surfels under it,
    `surfels_under`, times the mean of `direct_at(points, normals)` at the feet, plus their
    mean `later_bounces` (S, 3), the light of bounces after the first that the surfels send)
    times the share the gather dropped. `emission_seen` (S, 3): the emission the surfels saw
    where it is gathered, not traced as lamps (bake.py; zeros otherwise): theirs stands for the
    foot's. `surfel_open` (S,): the openness of the surfels' centers (enclosure.py): the
    surfels under a foot are the nearest open ones (a foot beside a box lies nearer to the
    floor's pieces under the box than to those beside it, and those send nothing; a piece
    straddling the box's edge gathered its later bounces at its center, under the box).
    """
    if feet.count == 0:
        return np.zeros((0, 3), np.float32)
    s = surfels_under(surfels, feet.triangle, feet.point[:, FOOT_ANGLES.size // 2],
                      feet.plane_normal, surfel_open >= OPEN_SURFEL, UNDER_SURFELS, feet.out)
    k = FOOT_ANGLES.size
    direct = direct_at(feet.point.reshape(-1, 3), np.repeat(feet.plane_normal, k, axis=0)
                       ).reshape(-1, k, 3).mean(axis=1)
    # Each surfel's later bounces were gathered at one point of its leaf or group: the mean
    # of the nearest few stands for the light at the foot.
    albedo = surfels.albedo[s].mean(axis=1)
    borrowed = (surfels.albedo[s] * emission_seen[s]
                + later_bounces[s] * surfel_open[s, None]).mean(axis=1)
    radiance = albedo * direct + borrowed
    return (radiance * feet.below[:, None]).astype(np.float32)
