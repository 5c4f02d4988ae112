"""The gather's rule constants: the one home of the numbers kernels/raster.h and
kernels/gather.cl test nodes and fragments against. They reach C as -D options
(`kernel_defines`, which every build of gather.cl takes; the kernels define no defaults and
refuse to build without them) and the numpy twin (gather_reference.py) imports them, so the
kernel and its twin cannot drift apart; the twin's copies of the tests that take several of
them (`own_convex_surface`, `own_plane`, `rect_stretch`, `solid_angle_correction`) live here
too. docs/design.md section 4 says what each rule does.
"""

from __future__ import annotations

import numpy as np

# Raster cube compositing (raster.h raster_add).
DEPTH_TOL = 0.02        # relative depth within which a fragment joins the front layer
BACK_TOL = 0.05         # relative depth past a full back layer's nearest that it hides
PLANE_SAME_COS = 0.99   # two flat fragments this parallel ...
PLANE_TOL = 0.02        # ... and this close (relative distance) lie on one plane
PLANE_FILLS = 0.05      # a front plane covering this much of a full pixel hides what is behind
FRONT_FILLS = 0.85      # a front layer covering this much of its pixel fills it (plane hiding)
GEO_SAME_COS = 0.99999  # a geometric normal this close to the shading one: no mask
BLACK_HIDDEN = 1        # 1: a facing fragment joining a front layer hides its black coverage
PLANE_JOINS = 0         # 1: a fragment on the front layer's plane joins it whatever its depth

# Drawing (raster.h splat_exact, gather.cl draw_surfel / node_test / node_splat).
RECT_SPLATS = 1         # 1: a flat splat is a rectangle shaped by its foreshortening, not a square
RECT_MIN = 0.2          # ... foreshortened to no less than this (grazing views) ...
RECT_MAX = 3.0          # ... its sides at most this many times (squared) apart
SUBS = 2                # subsamples per pixel edge of exactly drawn primitives
DISK_SPREAD = 1.25      # exactly drawn disks are this much wider, at 1 / DISK_SPREAD^2 coverage
NEAR_RADII = 4.0        # surfels closer than this many radii are drawn exactly
SLIVER_REACH = 64.0     # slivers longer than this many radii are squares past there
FLAT_CLUSTER = 0.99     # |area vector| / area from which a cluster is drawn on its plane
BACK_FACING_SHARE = 0.02  # a cluster faces away below this share of its two-sided area
SPHERE_FACTOR = 4.0     # a splatted node's bounding sphere: at most this many max_solid_angle
CLUTTERED_SPHERE_FACTOR = 1.0  # ... this many for a node with objects standing on it
OPEN_BEHIND = 1         # 1: a splat-sized cluster centered behind a full pixel's front plane,
                        # not wholly, is opened (gather.cl open_if_behind)
SOLID_ANGLE_CORRECTION = 1  # 1: a flat cluster's solid angle corrected for its extent
OWN_CONVEX_COS = 0.866  # a back-facing surfel this parallel to the receiver (30 degrees),
                        # the receiver at most as far behind its plane as the receiver's own
                        # convex surface bending away from the surfel puts it, is that
                        # surface's: skipped, not a black disk over the receiver (2: off)
OWN_CONVEX_REACH = 2.0  # ... when the receiver lies within this many of its radii of its axis
OWN_CONVEX_DEPTH = 0.05  # ... and behind its plane by at most that plus this many radii (the
                         # sag of a mesh's flat triangles under smooth shading normals)
OWN_PLANE = 1           # 1: a facing surfel as parallel, the receiver on its disk (within
                        # DISK_SPREAD radii of its center, at most OWN_CONVEX_DEPTH radii in
                        # front of its plane) is skipped: it shows only its edge (0: off)
CONTACT_COS = 0.5       # AO contact: the other surface faces the receiver this squarely ...
CONTACT_REACH = 1.5     # ... and the receiver is within this many of its radii

RULES: dict[str, float | int] = {
    "DEPTH_TOL": DEPTH_TOL, "BACK_TOL": BACK_TOL, "PLANE_SAME_COS": PLANE_SAME_COS,
    "PLANE_TOL": PLANE_TOL, "PLANE_FILLS": PLANE_FILLS, "FRONT_FILLS": FRONT_FILLS,
    "GEO_SAME_COS": GEO_SAME_COS, "PLANE_JOINS": PLANE_JOINS, "BLACK_HIDDEN": BLACK_HIDDEN,
    "OPEN_BEHIND": OPEN_BEHIND,
    "RECT_SPLATS": RECT_SPLATS, "RECT_MIN": RECT_MIN, "RECT_MAX": RECT_MAX,
    "SUBS": SUBS, "DISK_SPREAD": DISK_SPREAD, "NEAR_RADII": NEAR_RADII,
    "SLIVER_REACH": SLIVER_REACH, "FLAT_CLUSTER": FLAT_CLUSTER,
    "BACK_FACING_SHARE": BACK_FACING_SHARE, "SPHERE_FACTOR": SPHERE_FACTOR,
    "CLUTTERED_SPHERE_FACTOR": CLUTTERED_SPHERE_FACTOR,
    "CONTACT_COS": CONTACT_COS, "CONTACT_REACH": CONTACT_REACH,
    "SOLID_ANGLE_CORRECTION": SOLID_ANGLE_CORRECTION, "OWN_CONVEX_COS": OWN_CONVEX_COS,
    "OWN_CONVEX_REACH": OWN_CONVEX_REACH, "OWN_CONVEX_DEPTH": OWN_CONVEX_DEPTH,
    "OWN_PLANE": OWN_PLANE,
}
"""Name in C -> value, for `kernel_defines`."""


def own_convex_surface(cos_normals: float, depth: float, lateral2: float, radius: float) -> bool:
    """The twin's OWN_CONVEX_* test (gather.cl draw_surfel): a back-facing surfel of `radius`
    whose normal makes `cos_normals` with the receiver's, the receiver `depth` behind its
    plane and `lateral2` (squared) from its axis, lies on the receiver's own convex surface."""
    return (cos_normals >= OWN_CONVEX_COS and lateral2 <= (OWN_CONVEX_REACH * radius) ** 2
            and depth <= np.sqrt(max(0.0, lateral2) * max(0.0, 1.0 - cos_normals ** 2))
            + OWN_CONVEX_DEPTH * radius)


def kernel_defines() -> dict[str, str]:
    """The -D options of every gather.cl build: floats as single-precision literals."""
    return {name: f"{value!r}f" if isinstance(value, float) else str(value)
            for name, value in RULES.items()}


def solid_angle_correction(n: np.ndarray, w: np.ndarray, he: np.ndarray, dist: float) -> float:
    """The factor gather.cl node_splat applies to a flat cluster's solid angle (for the twin,
    gather_reference.py): `n` its plane's unit normal, `w` the unit direction from it to the
    receiver, `he` its box's half extents, `dist` the distance: 1 + (15 w^T C w - 3 tr C) /
    (2 dist^2), C the surfels' spread (uniform over the box, projected onto the plane),
    clamped to [0.5, 1.5]; 1 with the rule off."""
    if not SOLID_ANGLE_CORRECTION:
        return 1.0
    c = he * he / 3.0
    pw = w - (w @ n) * n
    tr = float(c.sum() - (n * n) @ c)
    ratio = 1.0 + (15.0 * float((pw * pw) @ c) - 3.0 * tr) / (2.0 * dist * dist)
    return min(max(ratio, 0.5), 1.5)


def own_plane(cos_normals: float, height: float, distance2: float, radius: float) -> bool:
    """The twin's OWN_PLANE test (gather.cl draw_surfel): a facing surfel of `radius` whose
    normal makes `cos_normals` with the receiver's, the receiver `height` in front of its plane
    and `distance2` (squared) from its center, has the receiver on its disk."""
    return bool(OWN_PLANE and cos_normals >= OWN_CONVEX_COS and height <= OWN_CONVEX_DEPTH * radius
                and distance2 <= (DISK_SPREAD * radius) ** 2)


_FACE_AXES = ((2, 1.0, 0, 1), (0, 1.0, 1, 2), (0, -1.0, 1, 2), (1, 1.0, 0, 2), (1, -1.0, 0, 2))
"""Per face: the local axis along it, its sign, and the axes of the face coordinates a, b."""


def rect_stretch(face: int, a: float, b: float, u: np.ndarray, pn) -> float:
    """raster.h splat_square with RECT_SPLATS: a flat splat (local plane normal `pn`) seen along
    u is foreshortened by |u . pn| across the direction pn leans away from u; the splat's
    rectangle keeps the square's area on the face, its sides in the ratio s^2 (returned:
    half-widths h s along a, h / s along b) of that foreshortened footprint's spreads along a
    and b, s within [1 / RECT_MAX, RECT_MAX]."""
    if pn is None:
        return 1.0
    perp = pn - (pn @ u) * u
    length = float(np.linalg.norm(perp))
    if length <= 1e-4:
        return 1.0
    perp, c = perp / length, max(abs(float(u @ pn)), RECT_MIN)
    axis, sign, ia, ib = _FACE_AXES[face]
    dm = sign * perp[axis]
    da, db = perp[ia] - a * dm, perp[ib] - b * dm
    if da * da + db * db <= 1e-12:
        return 1.0
    va, vb = c * c * da * da + db * db, c * c * db * db + da * da
    return float(np.clip((va / vb) ** 0.25, 1.0 / RECT_MAX, RECT_MAX))
