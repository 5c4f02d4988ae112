"""Slow, obvious numpy twin of `kernels/gather.cl` and `kernels/raster.h`: the same traversal
order, splatting and compositing, one receiver at a time in Python (tests compare it with the
kernel on small random scenes); the rule constants are the kernel's own (`gather_rules.py`).

`raytraced_gather.py` holds a second, independent answer to what the gather estimates: the
same surfel radiance seen by brute-force ray tracing against the triangles.
"""

from __future__ import annotations

import numpy as np

from .cluster_tree import ClusterTree, node_area
from .frame import tangent_frame
from .gather_rules import (
    BACK_FACING_SHARE,
    BACK_TOL,
    BLACK_HIDDEN,
    CLUTTERED_SPHERE_FACTOR,
    CONTACT_COS,
    CONTACT_REACH,
    DEPTH_TOL,
    DISK_SPREAD,
    FLAT_CLUSTER,
    FRONT_FILLS,
    GEO_SAME_COS,
    NEAR_RADII,
    OPEN_BEHIND,
    PLANE_FILLS,
    PLANE_JOINS,
    PLANE_SAME_COS,
    PLANE_TOL,
    RECT_SPLATS,
    SLIVER_REACH,
    SPHERE_FACTOR,
    SUBS,
    own_convex_surface,
    own_plane,
    rect_stretch,
    solid_angle_correction,
)
from .raster_cube import pixel_directions, pixel_of, pixel_solid_angles, pixel_weights
from .records import NODE_CLUTTERED, NODE_SEPARATED, SURFEL_TRIANGLE, SURFEL_TWO_SIDED
from .sh import eval_lobe_corrected, eval_two_sided


def _overlap(lo0: float, hi0: float, lo1: float, hi1: float) -> float:
    return max(0.0, min(hi0, hi1) - max(lo0, lo1))


def _splat_depth(w: np.ndarray, u: np.ndarray, z: float, pn: np.ndarray, reach: float) -> float:
    dn = float(w @ pn)
    if abs(dn) < 1e-6:
        return z + reach
    return float(np.clip(z * float(u @ pn) / dn, z - reach, z + reach))


class RasterCube:
    """One receiver's raster cube (see kernels/raster.h for the layout and the rules)."""

    def __init__(self, res: int):
        self.res = res
        self.npix = 3 * res * res
        self.d = 2.0 / res
        self.front_z = np.full(self.npix, np.inf)
        self.front_zmax = np.full(self.npix, np.inf)
        self.front_cov = np.zeros(self.npix)
        self.front_rgb = np.zeros((self.npix, 3))
        self.back_cov = np.zeros(self.npix)
        self.back_rgb = np.zeros((self.npix, 3))
        self.back_z = np.full(self.npix, np.inf)
        self.front_plane = np.zeros((self.npix, 4))
        self.front_plane_cov = np.zeros(self.npix)
        self.front_facing = np.zeros(self.npix, bool)  # the front holds a facing fragment
        self.front_black = np.zeros(self.npix)  # its black coverage not hidden (BLACK_HIDDEN)
        self.solid_angle = pixel_solid_angles(res)

    def pixel(self, face: int, i: int, j: int) -> int:
        r = self.res
        return i + r * j if face == 0 else r * r + (face - 1) * r * (r // 2) + i + r * j

    def on_front_plane(self, p: int, plane) -> bool:
        """Whether `plane` is pixel p's front-layer plane (raster.h's same-plane test)."""
        if plane is None or not self.front_plane_cov[p] > 0:
            return False
        fp = self.front_plane[p]
        return bool(fp[:3] @ plane[:3] > PLANE_SAME_COS
                    and abs(fp[3] - plane[3]) <= PLANE_TOL * fp[3])

    def front_fills(self, p: int) -> bool:
        """Whether pixel p's front layer fills it, half of it by its plane: what lies wholly
        behind that plane is hidden (raster.h raster_add)."""
        return bool(self.front_cov[p] >= FRONT_FILLS and self.front_plane_cov[p] >= PLANE_FILLS)

    def behind_front(self, u: np.ndarray, box_center: np.ndarray, box_he: np.ndarray) -> int:
        """raster.h raster_behind_front: a cluster in local direction u, its box (center
        relative to the receiver, half extents; world) against the plane of a front layer that
        fills the pixel there: 0 none or in front, 1 its center behind, 2 all of it behind."""
        p = int(pixel_of(self.res, u[None])[0])
        if p < 0 or not self.front_fills(p):
            return 0
        fp = self.front_plane[p]
        behind = float(fp[:3] @ box_center - fp[3] * (1 + PLANE_TOL))
        if behind <= 0:
            return 0
        return 2 if behind > float(np.abs(fp[:3]) @ box_he) else 1

    def keep_plane(self, p: int, cov: float, plane, replace: bool) -> None:
        """raster.h raster_keep_plane: the front layer's largest flat fragment's plane, with
        the coverage of its coplanar pieces."""
        if not replace and self.on_front_plane(p, plane):
            self.front_plane_cov[p] += cov
            return
        if plane is not None and (replace or cov > self.front_plane_cov[p]):
            self.front_plane[p] = plane
            self.front_plane_cov[p] = cov
        elif replace:
            self.front_plane_cov[p] = 0.0

    def add(self, p: int, cov: float, col: np.ndarray, z: float, extent: float,
            plane: np.ndarray | None = None, box: tuple | None = None,
            facing: bool = True) -> None:
        """One fragment (raster.h raster_add); `plane`: (n world, d > 0) or None, `box`:
        (center relative to the receiver, half extents) or None; `facing`: False for a back
        face (black), hidden unless it lies in front of a front layer holding a facing fragment."""
        if not cov > 0:
            return
        zlo, zhi = z - extent, z + extent
        if box is not None and self.front_fills(p):
            n, d = self.front_plane[p, :3], self.front_plane[p, 3]
            if n @ box[0] - np.abs(n) @ box[1] > d * (1 + PLANE_TOL):
                return  # wholly behind the plane of a front layer that fills the pixel
        overlaps = zhi >= self.front_z[p] * (1 - DEPTH_TOL)
        if overlaps and not facing and self.front_facing[p]:
            return  # a back face not in front of a surface facing the receiver: hidden
        same_plane = bool(PLANE_JOINS and self.on_front_plane(p, plane)
                          and bool(facing) == bool(self.front_facing[p]))
        if not same_plane and zlo > self.front_zmax[p] * (1 + DEPTH_TOL):
            if self.back_cov[p] >= 1.0 and zlo > self.back_z[p] * (1 + BACK_TOL):
                return  # behind a back layer that fills the pixel
            self.back_z[p] = min(self.back_z[p], zlo)
            self.back_cov[p] += cov
            self.back_rgb[p] += cov * col
        elif overlaps or same_plane:
            added = cov
            if BLACK_HIDDEN:  # a facing fragment hides the layer's black, up to its coverage
                if facing:
                    hide = min(cov, self.front_black[p])
                    added = cov - hide
                    self.front_black[p] -= hide
                else:
                    self.front_black[p] += cov
            self.front_facing[p] |= facing
            self.front_z[p] = min(self.front_z[p], zlo)
            self.front_zmax[p] = max(self.front_zmax[p], zhi)
            self.keep_plane(p, cov, plane, False)
            self.front_cov[p] += added
            self.front_rgb[p] += cov * col
        else:
            self.back_z[p] = min(self.back_z[p], self.front_z[p])
            self.back_cov[p] += self.front_cov[p]
            self.back_rgb[p] += self.front_rgb[p]
            self.front_z[p], self.front_zmax[p] = zlo, zhi
            self.front_facing[p] = facing
            self.front_black[p] = 0.0 if facing or not BLACK_HIDDEN else cov
            self.keep_plane(p, cov, plane, True)
            self.front_cov[p] = cov
            self.front_rgb[p] = cov * col

    def integrate(self, weights: np.ndarray, geometric: np.ndarray | None = None) -> np.ndarray:
        """Cosine-weighted sum; pixels below the plane of `geometric` (local frame) dropped."""
        return self.pixel_values(weights, geometric).sum(axis=0)

    def pixel_values(self, weights: np.ndarray, geometric: np.ndarray | None = None
                     ) -> np.ndarray:
        """Each pixel's composited radiance times its weight, float64 (npix, 3): the terms
        `integrate` sums (pixels below the plane of `geometric` are 0)."""
        fc, bc = self.front_cov, self.back_cov
        if geometric is not None and geometric[2] < GEO_SAME_COS:
            weights = np.where(pixel_directions(self.res) @ geometric > 0, weights, 0.0)
        back_visible = np.minimum(bc, np.maximum(0.0, 1.0 - fc))
        scale = np.where(bc > 0, back_visible / np.where(bc > 0, bc, 1), 0.0)
        pix = self.front_rgb + self.back_rgb * scale[:, None]
        return pix * weights[:, None]

    def cover_all(self) -> None:
        """Everything covered (the AO bake's contact)."""
        self.front_cov[:] = 1.0
        self.front_z[:] = 0.0
        self.front_zmax[:] = 0.0
        self.front_facing[:] = False
        self.front_black[:] = 0.0

    def integrate_open(self, weights: np.ndarray, geometric: np.ndarray | None = None
                       ) -> np.ndarray:
        """The uncovered part, cosine-weighted (the AO bake; directions below the plane of
        `geometric` count as covered), in three equal channels."""
        if geometric is not None and geometric[2] < GEO_SAME_COS:
            weights = np.where(pixel_directions(self.res) @ geometric > 0, weights, 0.0)
        fc = self.front_cov
        cover = fc + np.minimum(self.back_cov, np.maximum(0.0, 1.0 - fc))
        # Capped at 1 but for the front plane's excess (one surface's overlaps make up for
        # its gaps), as raster.h.
        cover = np.minimum(cover, 1.0) + np.maximum(0.0, self.front_plane_cov - 1.0)
        return np.full(3, float(((1.0 - cover) * weights).sum()))

    @staticmethod
    def face_coords(face: int, u: np.ndarray) -> tuple[float, float, float]:
        x, y, z = u
        m, a, b = [(z, x, y), (x, y, z), (-x, y, z), (y, x, z), (-y, x, z)][face]
        if m > 0:
            a, b = a / m, b / m
        return m, a, b

    @staticmethod
    def face_direction(face: int, a: float, b: float) -> np.ndarray:
        return np.array([(a, b, 1.0), (1.0, a, b), (-1.0, a, b), (a, 1.0, b), (a, -1.0, b)][face])

    def splat_square(self, u, omega, col, z, extent, pn=None, reach=0.0, plane=None,
                     box=None, facing: bool = True) -> None:
        """A square of solid angle omega toward u; with a plane normal `pn` (local frame),
        each pixel's depth is on that plane, within `reach` of z (raster.h splat_depth)."""
        d = self.d
        pieces, share = [], 0.0
        for face in range(5):
            m, a, b = self.face_coords(face, u)
            if m <= 0 or abs(a) > 2 or abs(b) > 2:
                continue
            j = 1 + a * a + b * b
            h = 0.5 * np.sqrt(omega * j * np.sqrt(j))
            s = rect_stretch(face, a, b, u, pn) if RECT_SPLATS else 1.0
            ha, hb = h * s, h / s
            pieces.append((face, a, b, h, ha, hb))
            share += _overlap(a - ha, a + ha, -1, 1) * _overlap(b - hb, b + hb, -1, 1) / (4 * h * h)
        if not share > 0:
            return
        for face, a, b, h, ha, hb in pieces:
            scale = omega / (4 * h * h * share)
            bmin = -1.0 if face == 0 else 0.0
            rows = self.res if face == 0 else self.res // 2
            i0 = max(0, int(np.floor((a - ha + 1) / d)))
            i1 = min(self.res - 1, int(np.floor((a + ha + 1) / d)))
            j0 = max(0, int(np.floor((b - hb - bmin) / d)))
            j1 = min(rows - 1, int(np.floor((b + hb - bmin) / d)))
            for jj in range(j0, j1 + 1):
                ob = _overlap(b - hb, b + hb, bmin + jj * d, bmin + (jj + 1) * d)
                for ii in range(i0, i1 + 1):
                    oa = _overlap(a - ha, a + ha, -1 + ii * d, -1 + (ii + 1) * d)
                    p = self.pixel(face, ii, jj)
                    zp = z
                    if pn is not None:
                        w = self.face_direction(face, -1 + (ii + 0.5) * d, bmin + (jj + 0.5) * d)
                        zp = _splat_depth(w / np.linalg.norm(w), u, z, pn, reach)
                    self.add(p, oa * ob * scale / self.solid_angle[p], col, zp, extent,
                             plane, box, facing)

    def splat_exact(self, is_triangle: bool, p, v1, v2, r, col, facing: bool = True) -> None:
        """A near triangle piece (corner p, edges v1, v2) or disk (center p, normal v1,
        radius r) drawn with SUBS x SUBS rays per pixel (kernels/raster.h splat_exact)."""
        d = self.d
        if is_triangle:
            c = p + (v1 + v2) / 3
            reach = max(np.linalg.norm(p - c), np.linalg.norm(p + v1 - c),
                        np.linalg.norm(p + v2 - c))
            weight = 1 / SUBS**2
        else:
            c, reach, weight = p, r * DISK_SPREAD, 1 / (SUBS**2 * DISK_SPREAD**2)
        dist = np.linalg.norm(c)
        chat = c / dist
        alpha = np.arcsin(reach / dist) if dist > reach else np.pi
        cos_limit = np.cos(min(alpha + 1.5 / self.res, np.pi))
        for face in range(5):
            rows = self.res if face == 0 else self.res // 2
            bmin = -1.0 if face == 0 else 0.0
            for jj in range(rows):
                for ii in range(self.res):
                    a0, b0 = -1 + ii * d, bmin + jj * d
                    w = self.face_direction(face, a0 + 0.5 * d, b0 + 0.5 * d)
                    if (w / np.linalg.norm(w)) @ chat < cos_limit:
                        continue
                    hits, zsum = 0, 0.0
                    for sj in range(SUBS):
                        for si in range(SUBS):
                            ws = self.face_direction(face, a0 + (si + 0.5) * d / SUBS,
                                                     b0 + (sj + 0.5) * d / SUBS)
                            t = _exact_hit(is_triangle, ws / np.linalg.norm(ws), p, v1, v2,
                                           reach)
                            if t > 0:
                                hits += 1
                                zsum += t
                    if hits:
                        self.add(self.pixel(face, ii, jj), hits * weight, col, zsum / hits, 0.0,
                                 facing=facing)


def _exact_hit(is_triangle: bool, w: np.ndarray, a: np.ndarray, e1: np.ndarray,
               e2: np.ndarray, r: float) -> float:
    """Distance along w from the origin to the disk (center a, normal e1, radius r) or the
    triangle (a, a + e1, a + e2), or 0 for a miss (kernels/raster.h exact_hit)."""
    if not is_triangle:
        wn = float(w @ e1)
        if wn == 0:
            return 0.0
        t = float(a @ e1) / wn
        q = w * t - a
        return t if t > 0 and q @ q <= r * r else 0.0
    pv = np.cross(w, e2)
    det = e1 @ pv
    if abs(det) < 1e-20:
        return 0.0
    tv = -a
    u = (tv @ pv) / det
    if u < 0 or u > 1:
        return 0.0
    qv = np.cross(tv, e1)
    v = (w @ qv) / det
    if v < 0 or u + v > 1:
        return 0.0
    t = (e2 @ qv) / det
    return t if t > 0 else 0.0


def gather_reference(tree: ClusterTree, position: np.ndarray, normal: np.ndarray,
                     surfel_radiance: np.ndarray, *, res: int = 8, max_solid_angle: float = 0.03,
                     offset: float = 1e-4, geometric_normal: np.ndarray | None = None,
                     max_distance: float = np.inf, occlusion: bool = False) -> np.ndarray:
    """E / pi at each point, float64 (N, 3); arguments as `Gatherer.gather` (`occlusion`:
    the uncovered fraction instead, as an occlusion Gatherer)."""
    power = tree.node_power(surfel_radiance).astype(np.float64)
    radiance = np.asarray(surfel_radiance, np.float64)[tree.surfel_order]
    weights = pixel_weights(res)
    out = np.zeros((len(position), 3))
    geo = np.asarray(normal if geometric_normal is None else geometric_normal, np.float64)
    for r_i, (x0, n0) in enumerate(zip(np.asarray(position, np.float64),
                                       np.asarray(normal, np.float64))):
        rc, frame = render_cube(tree, power, radiance, x0, n0, res=res,
                                max_solid_angle=max_solid_angle, offset=offset,
                                max_distance=max_distance, occlusion=occlusion)
        integrate = rc.integrate_open if occlusion else rc.integrate
        out[r_i] = integrate(weights, frame @ geo[r_i]) / np.pi
    return out


def render_cube(tree: ClusterTree, power: np.ndarray, radiance: np.ndarray, x0: np.ndarray,
                n0: np.ndarray, *, res: int = 8, max_solid_angle: float = 0.03,
                offset: float = 1e-4, max_distance: float = np.inf,
                occlusion: bool = False) -> tuple[RasterCube, np.ndarray]:
    """One receiver's raster cube after the traversal (the kernel's `gather` for one work-item)
    and its local frame (float64 (3, 3), rows T, B, N). `power`: `tree.node_power` of the
    radiance; `radiance`: float64 (S, 3) in tree order."""
    nodes, surfels = tree.nodes, tree.surfels
    near_omega = 2 * (2.0 / res) ** 2
    slack = 2.0 * offset if occlusion else 0.0  # AO: contact from behind the plane counts
    nn = n0 / np.linalg.norm(n0)
    x = x0 + offset * nn
    t, b = tangent_frame(nn)
    frame = np.stack([t, b, nn])
    rc = RasterCube(res)
    stack = [0]
    while stack:
        ni = stack.pop()
        nd = nodes[ni]
        lo, hi = nd["lo"].astype(np.float64), nd["hi"].astype(np.float64)
        bc, he = 0.5 * (lo + hi), 0.5 * (hi - lo)
        if nn @ (bc - x) + np.abs(nn) @ he <= -slack:
            continue
        q = np.abs(x - bc)
        gap = np.maximum(q - he, 0.0)
        if gap @ gap > max_distance**2:
            continue  # entirely beyond the AO distance
        straddles = (q + he) @ (q + he) > max_distance**2
        inside = bool(np.all(x >= lo) and np.all(x <= hi))
        dv = nd["center"] - x
        dist2 = dv @ dv
        if not inside and dist2 > he @ he:
            dist = np.sqrt(dist2)
            w = -dv / dist
            area = float(eval_two_sided(nd["sh_area"], nd["area_vector"], w))
            if area <= 0:
                continue
            omega = area / dist2
            sphere = np.pi * (he @ he) / dist2
            factor = CLUTTERED_SPHERE_FACTOR if nd["flags"] & NODE_CLUTTERED else SPHERE_FACTOR
            if (omega < max_solid_angle and sphere < factor * max_solid_angle
                    and not nd["flags"] & NODE_SEPARATED):
                if straddles:  # AO: the share of its depth range within the distance
                    near = float(np.sqrt(gap @ gap))
                    span = float(np.sqrt((q + he) @ (q + he))) - near
                    omega *= min(max((max_distance - near) / span, 0.0), 1.0) \
                        if span > 0 else 1.0
                u = frame @ (-w)
                if u[2] <= 0:
                    continue
                # Centered behind a full pixel's front plane, not wholly: opened (OPEN_BEHIND,
                # gather.cl open_if_behind).
                if not (OPEN_BEHIND and rc.behind_front(u, bc - x, he) == 1):
                    col = np.maximum(eval_lobe_corrected(power[ni, :, :9], power[ni, :, 9:], w),
                                     0) / area
                    v = nd["area_vector"].astype(np.float64)
                    total = float(node_area(nodes, ni))
                    vl = float(np.linalg.norm(v))
                    pn = frame @ v / vl if vl >= FLAT_CLUSTER * total else None
                    plane = _oriented_plane(v / vl, -w * dist) if pn is not None else None
                    if pn is not None:
                        omega *= solid_angle_correction(v / vl, w, he, dist)
                    facing = float(eval_lobe_corrected(nd["sh_area"], nd["area_vector"], w)) \
                        > BACK_FACING_SHARE * area
                    rc.splat_square(u, omega, col, dist, float(np.abs(w) @ he), pn,
                                    float(np.linalg.norm(he)), plane, (bc - x, he), facing)
                    continue
        if nd["first_child"] >= 0:
            stack.append(int(nd["first_child"]) + 1)
            stack.append(int(nd["first_child"]))
            continue
        for s in range(int(nd["surfel_begin"]), int(nd["surfel_begin"] + nd["surfel_count"])):
            _draw_surfel(rc, surfels[s], radiance[s], x, frame, nn, near_omega,
                         max_distance, slack if occlusion else None)
    return rc, frame


def _draw_surfel(rc: RasterCube, s, radiance, x, frame, nn, near_omega,
                 max_distance: float = np.inf, contact: float | None = None) -> None:
    p, n, r = s["position"].astype(np.float64), s["normal"].astype(np.float64), float(s["radius"])
    c = p - x
    d2 = c @ c
    if contact is not None:  # AO: a surface touching the receiver from behind hides all
        depth = float(n @ c)  # how far the receiver is behind the surfel's plane
        if n @ nn < -CONTACT_COS and 0 <= depth < contact \
                and d2 - depth * depth < (CONTACT_REACH * r) ** 2:
            rc.cover_all()
            return
    if d2 <= 0 or d2 > max_distance**2:
        return
    d = np.sqrt(d2)
    cos_emit = -(n @ c) / d
    facing = cos_emit >= 0
    ndot = n @ nn
    if not facing:  # back-facing: black, but it hides what is behind it
        if int(s["flags"]) & SURFEL_TWO_SIDED:
            return  # its backward twin draws this side
        depth = -cos_emit * d  # a neighbor's disk over the receiver's own convex surface
        if own_convex_surface(ndot, depth, d2 - depth * depth, r):
            return
        cos_emit, radiance = -cos_emit, np.zeros(3)
    elif own_plane(ndot, -(n @ c), d2, r):
        return  # the receiver on the disk: it shows only its edge
    if nn @ c + r * np.sqrt(max(0.0, 1 - ndot * ndot)) <= 0:
        return
    omega = float(s["area"]) * cos_emit / d2
    cl = frame @ c
    near = d < NEAR_RADII * r or omega > near_omega
    if not near and int(s["flags"]) & SURFEL_TRIANGLE and d < NEAR_RADII * SLIVER_REACH * r:
        v0 = s["v0"].astype(np.float64)
        corners = np.stack([v0, v0 + s["e1"], v0 + s["e2"]])
        reach = float(np.sqrt(np.max(np.sum((corners - p) ** 2, axis=1))))
        near = reach > 2.0 * r and d * rc.d < reach  # a sliver spanning a pixel
    if near:
        if int(s["flags"]) & SURFEL_TRIANGLE:
            rc.splat_exact(True, frame @ (s["v0"] - x), frame @ s["e1"].astype(np.float64),
                           frame @ s["e2"].astype(np.float64), 0.0, radiance, facing)
        else:
            nl = frame @ n
            rc.splat_exact(False, cl, nl, nl, r, radiance, facing)
    elif cl[2] > 0:
        rc.splat_square(cl / d, omega, radiance, d, r * np.sqrt(max(0.0, 1 - cos_emit**2)),
                        frame @ n, r, _oriented_plane(n, c),
                        (c, r * np.sqrt(np.maximum(0.0, 1.0 - n * n))), facing)


def _oriented_plane(n: np.ndarray, point: np.ndarray) -> np.ndarray | None:
    """The plane through `point` (relative to the receiver) with normal n, as (n, d) with
    d > 0 (the receiver on its near side); None through the receiver (gather.cl)."""
    d = float(n @ point)
    if d == 0.0:
        return None
    return np.append(n, d) if d > 0 else np.append(-n, -d)
