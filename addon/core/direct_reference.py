"""The numpy twins of direct.py's kernels: `direct_light_reference` and
`back_face_fraction_reference`.

Same sample sets as the kernels (generated in float32 with the same integer hash), then
float64 geometry and brute-force ray-triangle tests: slow and clear, for tests on small
scenes (tests/cl/test_direct.py, test_enclosure.py compare them with the kernels).
"""

from __future__ import annotations

import numpy as np

from .bvh import two_sided_triangles
from .direct import (
    AREA_NGON,
    AREA_SMALL,
    BACK_FACE_SAMPLES,
    EMITTER_RAY_SHORT,
    RAY_FAR,
    SPOT_RINGS,
    SPOT_SECTORS,
    check_points,
    ray_origins,
    shadow_epsilon,
    soft_falloff_of,
)
from .frame import tangent_frame
from .ray_reference import any_hit, first_facing, front_hit, nearest_hits, triangle_edges
from .scene import (
    LIGHT_AREA_RECT,
    LIGHT_POINT,
    LIGHT_SPOT,
    LIGHT_SUN,
    LIGHT_TRIANGLE,
    Lights,
    SceneArrays,
)
from .settings import BakeSettings


def _hash_u32(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.uint32).copy()
    x ^= x >> np.uint32(16)
    x *= np.uint32(0x7FEB352D)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x846CA68B)
    x ^= x >> np.uint32(16)
    return x


def _point_seed(p: np.ndarray) -> np.ndarray:
    bits = np.ascontiguousarray(p, np.float32).view(np.uint32)
    return _hash_u32(bits[:, 0] ^ _hash_u32(bits[:, 1] ^ _hash_u32(bits[:, 2])))


def _sample_rotation(seed: np.ndarray, light: int) -> np.ndarray:
    salt = np.uint32((0x9E3779B9 * (light + 1)) & 0xFFFFFFFF)
    h1 = _hash_u32(seed ^ salt)
    h2 = _hash_u32(h1 ^ np.uint32(0x68BC21EB))
    scale = np.float32(1.0 / 16777216.0)
    return np.stack([(h1 >> np.uint32(8)).astype(np.float32) * scale,
                     (h2 >> np.uint32(8)).astype(np.float32) * scale], axis=-1)


def _radical_inverse2(k: np.ndarray) -> np.ndarray:
    i = np.asarray(k, np.uint32).copy()
    i = (i << np.uint32(16)) | (i >> np.uint32(16))
    for shift, mask in [(8, 0x00FF00FF), (4, 0x0F0F0F0F), (2, 0x33333333), (1, 0x55555555)]:
        m, sh = np.uint32(mask), np.uint32(shift)
        i = ((i & m) << sh) | ((i >> sh) & m)
    return (i >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / 16777216.0)


def _samples2(n: int, rot: np.ndarray) -> np.ndarray:
    """float32 (N, n, 2): Hammersley set of n shifted by rot (N, 2) modulo 1."""
    k = np.arange(n)
    a = (k.astype(np.float32) + np.float32(0.5)) / np.float32(n)
    b = _radical_inverse2(k)
    s = np.stack([a[None, :] + rot[:, None, 0], b[None, :] + rot[:, None, 1]], axis=-1)
    return (s - np.floor(s)).astype(np.float32)


def _concentric_disk(u: np.ndarray) -> np.ndarray:
    a = 2.0 * u[..., 0].astype(np.float64) - 1.0
    b = 2.0 * u[..., 1].astype(np.float64) - 1.0
    first = np.abs(a) > np.abs(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(first, a, b)
        phi = np.where(first, (np.pi / 4) * (b / a), np.pi / 2 - (np.pi / 4) * (a / b))
    zero = (a == 0) & (b == 0)
    r = np.where(zero, 0.0, r)
    phi = np.where(zero, 0.0, phi)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def cosine_hemisphere(normal: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Cosine-distributed unit directions about unit normals (N, 3) from points u (N, K, 2) of
    the unit square (concentric disk, lifted): float64 (N, K, 3)."""
    d = _concentric_disk(u)
    z = np.sqrt(np.maximum(1.0 - np.sum(d * d, axis=-1), 0.0))
    t, b = tangent_frame(normal)
    return _unit(t[:, None] * d[..., :1] + b[:, None] * d[..., 1:]
                 + normal[:, None] * z[..., None])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def _cone_directions(axis: np.ndarray, omc: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N, K, 3) directions in the cones around axis (N, 3) with 1 - cos = omc (N,)."""
    t, b = tangent_frame(axis)
    rr = np.sum(d * d, axis=-1)
    om = omc[:, None]
    ct = 1.0 - rr * om
    g = np.sqrt(np.maximum(om * (2.0 - rr * om), 0.0))
    w = (t[:, None] * (d[..., 0] * g)[..., None] + b[:, None] * (d[..., 1] * g)[..., None]
         + axis[:, None] * ct[..., None])
    return _unit(w)


def back_face_fraction_reference(scene: SceneArrays, position, normal,
                                 samples: int = BACK_FACE_SAMPLES,
                                 max_open: int | None = None,
                                 emitters_two_sided: bool = True,
                                 near: float = 0.0, far: float = RAY_FAR) -> np.ndarray:
    """The numpy twin of `back_face_fraction` (brute force over all triangles)."""
    p, n = check_points(position, normal)
    p, n = p.astype(np.float64), _unit(n.astype(np.float64))
    count = p.shape[0]
    tris = triangle_edges(scene)
    org = ray_origins(p, n, float(np.float32(shadow_epsilon(scene, p.astype(np.float32)))))
    rot = _sample_rotation(_point_seed(p.astype(np.float32)), -1)
    w = cosine_hemisphere(n, _samples2(samples, rot))
    origins = np.repeat(org, samples, axis=0)
    facing = first_facing(origins, w.reshape(-1, 3), tris,
                          two_sided_triangles(scene) & emitters_two_sided, far)
    back = facing.reshape(count, samples) < 0
    if near > 0:
        close = any_hit(origins, w.reshape(-1, 3), np.full(origins.shape[0], np.float32(near)),
                        tris)
        back |= close.reshape(count, samples)
    fraction = back.mean(axis=1).astype(np.float32)
    if max_open is not None:  # the kernel stops at the max_open-th open ray: 0
        fraction[(~back).sum(axis=1) >= max_open] = 0.0
    return fraction


def touching_triangle_reference(scene: SceneArrays, position, normal, samples: int,
                                reach: float) -> tuple[np.ndarray, np.ndarray]:
    """The numpy twin of `touching_triangle`: (scene triangle int64 (N,), -1 for none;
    distance float (N,), `reach` for none)."""
    p, n = check_points(position, normal)
    p, n = p.astype(np.float64), _unit(n.astype(np.float64))
    org = ray_origins(p, n, float(np.float32(shadow_epsilon(scene, p.astype(np.float32)))))
    w = cosine_hemisphere(n, _samples2(samples, _sample_rotation(_point_seed(
        p.astype(np.float32)), -1)))
    index, dist, _ = nearest_hits(np.repeat(org, samples, axis=0), w.reshape(-1, 3),
                                  triangle_edges(scene), reach, front_only=True)
    index, dist = index.reshape(-1, samples), dist.reshape(-1, samples)
    best = np.argmin(dist, axis=1)
    rows = np.arange(index.shape[0])
    return index[rows, best], np.minimum(dist[rows, best], reach)


def _spot_attenuation(lights: Lights, li: int, dir_from_light: np.ndarray) -> np.ndarray:
    c = _dot(dir_from_light, lights.direction[li].astype(np.float64))
    cos_half = float(lights.spot_cos_half[li])
    smooth = float(lights.spot_smooth[li])
    if smooth <= 0:
        return (c > cos_half).astype(np.float64)
    f = np.clip((c - cos_half) / smooth, 0.0, 1.0)
    return f * f * (3.0 - 2.0 * f)


def _edge_term(a: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    c = np.cross(a, b)
    ln = np.linalg.norm(c, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        term = np.arctan2(ln, _dot(a, b)) * _dot(n, c) / ln
    return np.where(ln > 0, term, 0.0)


def _area_polygon(lights: Lights, li: int) -> np.ndarray:
    """float64 (V, 3) vertices of the area light's polygon (rectangle, or equal-area n-gon)."""
    c = lights.position[li].astype(np.float64)
    u = lights.axis_u[li].astype(np.float64)
    v = lights.axis_v[li].astype(np.float64)
    if lights.kind[li] == LIGHT_TRIANGLE:  # corner c, edges u and v
        return np.stack([c, c + u, c + v])
    if lights.kind[li] == LIGHT_AREA_RECT:
        su = np.array([-1.0, 1.0, 1.0, -1.0])
        sv = np.array([-1.0, -1.0, 1.0, 1.0])
    else:
        step = 2 * np.pi / AREA_NGON
        phi = step * np.arange(AREA_NGON)
        scale = np.sqrt(step / np.sin(step))
        su, sv = scale * np.cos(phi), scale * np.sin(phi)
    return c + su[:, None] * u + sv[:, None] * v


def _polygon_factor(poly: np.ndarray, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(N,) Lambert's edge sum of the polygon clipped to each point's upper hemisphere."""
    total = np.zeros(p.shape[0])
    ex = np.zeros_like(p)
    en = np.zeros_like(p)
    has_ex = np.zeros(p.shape[0], bool)
    has_en = np.zeros(p.shape[0], bool)
    nv = poly.shape[0]
    for k in range(nv):
        a = poly[k] - p
        b = poly[(k + 1) % nv] - p
        ha, hb = _dot(n, a), _dot(n, b)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = a + (b - a) * (ha / (ha - hb))[:, None]
        both = (ha >= 0) & (hb >= 0)
        leave = (ha >= 0) & (hb < 0)
        enter = (ha < 0) & (hb >= 0)
        total += np.where(both, _edge_term(a, b, n), 0.0)
        total += np.where(leave, _edge_term(a, np.where(leave[:, None], x, a), n), 0.0)
        total += np.where(enter, _edge_term(np.where(enter[:, None], x, b), b, n), 0.0)
        ex = np.where(leave[:, None], x, ex)
        en = np.where(enter[:, None], x, en)
        has_ex |= leave
        has_en |= enter
    closing = has_ex & has_en
    total += np.where(closing, _edge_term(ex, en, n), 0.0)
    return np.abs(total)


def _visible_weight(org, w, tmax, weight, tris) -> np.ndarray:
    """(N,) sum over the K samples of weight * visible (rays of zero weight are not cast)."""
    nk = w.shape[0] * w.shape[1]
    idx = np.flatnonzero(weight.reshape(nk) > 0)
    vis = np.zeros(nk, bool)
    o = np.repeat(org, w.shape[1], axis=0)
    vis[idx] = ~any_hit(o[idx], w.reshape(nk, 3)[idx], tmax.reshape(nk)[idx], tris)
    return np.sum(weight * vis.reshape(weight.shape), axis=1)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den, 1 where den = 0 (as the kernel: no sample above the horizon = unshadowed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / den, 1.0)


def _point_light_samples(sphere: bool, r: float, n, vo, axis, d):
    """(w, tmax, weight) at unit-disk points d (N, K, 2) of a point/spot light with radius:
    the kernel's point_light_sample."""
    if sphere:
        do2 = _dot(vo, vo)
        sin2 = np.minimum(r * r / do2, 1.0)
        omc = sin2 / (1.0 + np.sqrt(1.0 - sin2))
        w = _cone_directions(axis, omc, d)
        tc = _dot(vo[:, None], w)
        tmax = tc - np.sqrt(np.maximum(r * r - (do2[:, None] - tc * tc), 0.0))
        return w, tmax, np.maximum(_dot(n[:, None], w), 0.0)
    t, b = tangent_frame(axis)
    dq = vo[:, None] + (t[:, None] * d[..., :1] + b[:, None] * d[..., 1:]) * r
    tmax = np.linalg.norm(dq, axis=-1)
    w = dq / tmax[..., None]
    wgt = (np.maximum(_dot(n[:, None], w), 0.0) * np.maximum(_dot(axis[:, None], w), 0.0)
           / tmax**2)
    return w, tmax, wgt


def _spot_cone_fraction(lights: Lights, li: int, sphere: bool, r: float, n, vo, axis):
    """(N,) the kernel's spot_cone_fraction: the cone's share of a soft spot's weight."""
    spot_dir = lights.direction[li].astype(np.float64)
    cos_half, smooth = float(lights.spot_cos_half[li]), float(lights.spot_smooth[li])
    theta = np.arccos(np.clip(_dot(-axis, spot_dir), -1.0, 1.0))
    delta = np.arcsin(np.minimum(r / np.sqrt(_dot(vo, vo)), 1.0))
    cos_lo = np.cos(np.minimum(theta + delta, np.pi))
    cos_hi = np.cos(np.maximum(theta - delta, 0.0))
    i = np.arange(SPOT_RINGS)[:, None]
    j = np.arange(SPOT_SECTORS)[None, :]
    rho = np.sqrt((i + 0.5) / SPOT_RINGS)
    phi = (2 * np.pi / SPOT_SECTORS) * (j + 0.5 * (i % 2))
    d = np.stack([(rho * np.cos(phi)).ravel(), (rho * np.sin(phi)).ravel()], axis=-1)
    w, _, wgt = _point_light_samples(sphere, r, n, vo, axis,
                                     np.broadcast_to(d, (n.shape[0],) + d.shape))
    aw = np.sum(wgt * _spot_attenuation(lights, li, -w), axis=1)
    ww = wgt.sum(axis=1)
    grid = np.where(ww > 0, _ratio(aw, ww), _spot_attenuation(lights, li, -axis))
    return np.where(cos_lo > cos_half + smooth, 1.0, np.where(cos_hi <= cos_half, 0.0, grid))


def direct_light_reference(scene: SceneArrays, position, normal, settings: BakeSettings, *,
                           soft_falloff=None) -> np.ndarray:
    """Slow numpy twin of `direct_light` (no BVH): float32 (N, 3). For tests on small inputs."""
    p32, n32 = check_points(position, normal)
    count = p32.shape[0]
    out = np.zeros((count, 3))
    if count == 0:
        return out.astype(np.float32)
    # v0, e1, e2 rounded to float32 as TriangleBVH stores them, so both test the same triangles.
    tris = triangle_edges(scene)
    tris = tris.astype(np.float32).astype(np.float64)
    lights = scene.lights
    sphere = ~soft_falloff_of(lights, soft_falloff)
    p = p32.astype(np.float64)
    n = _unit(n32.astype(np.float64))
    org = ray_origins(p, n, float(np.float32(shadow_epsilon(scene, p32))))
    # A surface facing against the point within the offset covers it (direct_light's test).
    covered = front_hit(2.0 * p - org, org - p, 2.0, tris)
    seed = _point_seed(p32)
    ks = settings.light_samples
    far = np.full((count, 1), RAY_FAR)
    for li in range(lights.count):
        kind = int(lights.kind[li])
        power = lights.power[li].astype(np.float64)
        rot = _sample_rotation(seed, li)
        if kind == LIGHT_SUN:
            to_sun = -lights.direction[li].astype(np.float64)
            cosb = n @ to_sun
            half = float(lights.sun_half_angle[li])
            if half <= 0:
                w = np.broadcast_to(to_sun, (count, 1, 3))
                frac = _visible_weight(org, w, far, np.ones((count, 1)), tris)
            else:
                omc = np.full(count, 2.0 * np.sin(0.5 * np.float32(half)) ** 2)
                w = _cone_directions(np.broadcast_to(to_sun, (count, 3)), omc,
                                     _concentric_disk(_samples2(ks, rot)))
                cw = np.maximum(_dot(n[:, None], w), 0.0)
                num = _visible_weight(org, w, np.full((count, ks), RAY_FAR), cw, tris)
                frac = _ratio(num, cw.sum(axis=1))
            out += np.where(cosb > 0, cosb * frac / np.pi, 0.0)[:, None] * power
        elif kind in (LIGHT_POINT, LIGHT_SPOT):
            c = lights.position[li].astype(np.float64)
            v = c - p
            d2 = _dot(v, v)
            cosb = _dot(n, v) / np.sqrt(d2)
            vo = c - org
            do2 = _dot(vo, vo)
            dist_o = np.sqrt(do2)
            axis = vo / dist_o[:, None]
            r = float(lights.radius[li])
            spot = kind == LIGHT_SPOT
            hard = (r <= 0) | (sphere[li] & (do2 <= r * r))
            frac = np.zeros(count)
            if np.any(hard):
                h = np.flatnonzero(hard)
                # The cone from the point itself, not the offset ray origin (as the kernel).
                axis_p = v[h] / np.sqrt(d2[h])[:, None]
                att = _spot_attenuation(lights, li, -axis_p) if spot else np.ones(h.size)
                frac[h] = _visible_weight(org[h], axis[h][:, None], dist_o[h][:, None],
                                          att[:, None], tris)
            s = np.flatnonzero(~hard)
            if s.size:
                sph = bool(sphere[li])
                cone = np.ones(s.size)
                if spot:
                    axis_p = v[s] / np.sqrt(d2[s])[:, None]
                    cone = _spot_cone_fraction(lights, li, sph, r, n[s], v[s], axis_p)
                w, tmax, wgt = _point_light_samples(sph, r, n[s], vo[s], axis[s],
                                                    _concentric_disk(_samples2(ks, rot[s])))
                if spot:
                    wgt = wgt * _spot_attenuation(lights, li, -w)
                num = _visible_weight(org[s], w, tmax, wgt * (cone > 0)[:, None], tris)
                frac[s] = cone * _ratio(num, wgt.sum(axis=1))
            dd = d2 if sphere[li] else d2 + r * r
            e = np.where((cosb > 0) & (d2 > 0), cosb * frac / (4 * np.pi**2 * dd), 0.0)
            out += e[:, None] * power
        else:
            triangle = kind == LIGHT_TRIANGLE  # two-sided, like Cycles' emission
            corner = lights.position[li].astype(np.float64)
            nl = lights.direction[li].astype(np.float64)
            u = lights.axis_u[li].astype(np.float64)
            v = lights.axis_v[li].astype(np.float64)
            c = corner + (u + v) / 3 if triangle else corner
            a = np.linalg.norm(np.cross(u, v))
            area = 0.5 * a if triangle else (4 * a if kind == LIGHT_AREA_RECT else np.pi * a)
            pc = p - c
            front = pc @ nl != 0 if triangle else pc @ nl > 0
            if area <= 0 or not np.any(front):
                continue
            d2 = _dot(pc, pc)
            extent = np.linalg.norm(u) + np.linalg.norm(v)
            small = extent**2 < AREA_SMALL**2 * d2
            cr = np.maximum(-_dot(n, pc), 0.0) / np.sqrt(d2)
            cl_ = (np.abs(pc @ nl) if triangle else pc @ nl) / np.sqrt(d2)
            factor = np.where(small, area * cr * cl_ / (np.pi * d2),
                              _polygon_factor(_area_polygon(lights, li), p, n) / (2 * np.pi))
            s2 = _samples2(ks, rot)
            if triangle:  # uniform on the triangle
                sq = np.sqrt(s2[..., :1].astype(np.float64))
                q = corner + sq * (1 - s2[..., 1:]) * u + sq * s2[..., 1:] * v
            else:
                if kind == LIGHT_AREA_RECT:
                    q2 = 2.0 * s2.astype(np.float64) - 1.0
                else:
                    q2 = _concentric_disk(s2)
                q = c + q2[..., :1] * u + q2[..., 1:] * v
            dq = q - org[:, None]
            r2 = _dot(dq, dq)
            w = dq / np.sqrt(r2)[..., None]
            facing = np.abs(w @ nl) if triangle else np.maximum(-(w @ nl), 0.0)
            wgt = np.maximum(_dot(n[:, None], w), 0.0) * facing / r2
            tmax = np.sqrt(r2) * (1 - EMITTER_RAY_SHORT if triangle else 1.0)
            frac = _ratio(_visible_weight(org, w, tmax, wgt, tris), wgt.sum(axis=1))
            e = np.where(front & (factor > 0), factor * frac / (np.pi * area), 0.0)
            out += e[:, None] * power
    world = scene.world_color.astype(np.float64)
    if np.any(world > 0):
        kw = settings.world_samples
        rot = _sample_rotation(seed, lights.count)
        d = _concentric_disk(_samples2(kw, rot))
        z = np.sqrt(np.maximum(1.0 - np.sum(d * d, axis=-1), 0.0))
        t, b = tangent_frame(n)
        w = _unit(t[:, None] * d[..., :1] + b[:, None] * d[..., 1:] + n[:, None] * z[..., None])
        num = _visible_weight(org, w, np.full((count, kw), RAY_FAR), np.ones((count, kw)), tris)
        out += (num / kw)[:, None] * world
    out[covered] = 0.0
    return out.astype(np.float32)
