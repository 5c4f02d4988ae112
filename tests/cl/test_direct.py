"""Direct light kernel: record layout, numpy twin on random scenes, then closed forms per light
type, shadows, world occlusion, batching and cancel."""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from addon.core.direct import direct_light, kernel_defines
from addon.core.direct_reference import direct_light_reference
from addon.core.errors import BakeCancelled
from addon.core.records import LIGHT_RECORD_DTYPE
from addon.core.scene import (
    LIGHT_AREA_DISK,
    LIGHT_AREA_RECT,
    LIGHT_POINT,
    LIGHT_SPOT,
    LIGHT_SUN,
    LIGHT_TRIANGLE,
    Lights,
    SceneArrays,
    make_light,
)
from addon.core.settings import BakeSettings

PI = np.pi


def quad(center, u, v) -> np.ndarray:
    """Two triangles spanning the parallelogram center +- u +- v, normal along u x v."""
    c, u, v = (np.asarray(x, np.float64) for x in (center, u, v))
    p = [c - u - v, c + u - v, c + u + v, c - u + v]
    return np.array([[p[0], p[1], p[2]], [p[0], p[2], p[3]]], np.float32)


def scene_of(*parts, lights: Lights | None = None, world=(0, 0, 0)) -> SceneArrays:
    tris = (np.concatenate(parts).astype(np.float32) if parts
            else np.zeros((0, 3, 3), np.float32))
    return SceneArrays(tris, np.zeros_like(tris), np.zeros(len(tris), np.int32),
                       np.full((1, 3), 0.5, np.float32), np.zeros((1, 3), np.float32),
                       lights=lights if lights is not None else Lights.empty(),
                       world_color=world)


def floor(half: float = 3.0) -> np.ndarray:
    return quad((0, 0, 0), (half, 0, 0), (0, half, 0))


def on_floor(xs, y=0.0) -> tuple[np.ndarray, np.ndarray]:
    xs = np.asarray(xs, np.float64)
    p = np.column_stack([xs, np.full_like(xs, y), np.zeros_like(xs)]).astype(np.float32)
    return p, np.tile(np.float32([0, 0, 1]), (len(xs), 1))


def run(rt, scene, p, n, **kw):
    extra = {k: kw.pop(k) for k in ("soft_falloff", "batch_points", "cancel") if k in kw}
    return direct_light(rt, scene, p, n, BakeSettings(use_direct=True, **kw), **extra)


# ---------------------------------------------------------------------------------------------
# Layout and the numpy twin


def test_light_record_matches_c_struct(runtime):
    kern = runtime.kernel("direct.cl", "direct_light_layout", kernel_defines())
    names = ["position", "kind", "direction", "radius", "axis_u", "spot_cos_half", "axis_v",
             "spot_smooth", "power", "sun_half_angle", "flags"]
    d_out = runtime.empty(4 * (len(names) + 1))
    kern(runtime.queue, (1,), None, d_out)
    got = runtime.read(d_out, np.int32, (len(names) + 1,))
    want = [LIGHT_RECORD_DTYPE.itemsize] + [LIGHT_RECORD_DTYPE.fields[k][1] for k in names]
    assert sorted(names) == sorted(LIGHT_RECORD_DTYPE.names)
    assert got.tolist() == want


def random_lights(rng) -> Lights:
    def up(z=(1.0, 2.5)):
        return (*rng.uniform(-1, 1, 2), rng.uniform(*z))

    def down():
        d = rng.normal(size=3)
        d[2] = -abs(d[2]) - 0.5
        return d / np.linalg.norm(d)

    def axes(a, b, d):
        t = np.cross(d, [0.3, 0.5, 0.8])
        t /= np.linalg.norm(t)
        return t * a, np.cross(d, t) * b

    d1, d2, d3 = down(), down(), down()
    u1, v1 = axes(rng.uniform(0.1, 0.6), rng.uniform(0.1, 0.6), d1)
    u2, v2 = axes(rng.uniform(0.1, 0.6), rng.uniform(0.1, 0.6), d2)
    ch = np.cos(rng.uniform(0.3, 0.9))
    return Lights.concatenate([
        make_light(LIGHT_POINT, position=up(), power=rng.uniform(10, 100, 3)),
        make_light(LIGHT_POINT, position=up(), power=50, radius=rng.uniform(0.05, 0.4)),
        make_light(LIGHT_SPOT, position=up(), direction=d3, power=80, radius=0.2,
                   spot_cos_half=ch, spot_smooth=(1 - ch) * rng.uniform(0, 1)),
        make_light(LIGHT_SPOT, position=up(), direction=down(), power=80, spot_cos_half=ch,
                   spot_smooth=(1 - ch) * 0.5),
        make_light(LIGHT_SUN, direction=down(), power=3, sun_half_angle=rng.uniform(0, 0.1)),
        make_light(LIGHT_SUN, direction=down(), power=2),
        make_light(LIGHT_AREA_RECT, position=up(), direction=d1, axis_u=u1, axis_v=v1,
                   power=100),
        make_light(LIGHT_AREA_DISK, position=up(), direction=d2, axis_u=u2, axis_v=v2,
                   power=100),
        triangle_light(up(), u1 * 2, v1 * 2 + u1, 60),  # two-sided, an emissive triangle
    ])


def triangle_light(corner, e1, e2, power) -> Lights:
    """A LIGHT_TRIANGLE lamp as emitters.py makes them: corner, edges, normal e1 x e2."""
    return make_light(LIGHT_TRIANGLE, position=corner, direction=np.cross(e1, e2), axis_u=e1,
                      axis_v=e2, power=power)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_matches_numpy_reference(runtime, seed):
    rng = np.random.default_rng(seed)
    soup = (rng.uniform(-1, 1, (30, 1, 3)) * [1, 1, 0.4] + [0, 0, 0.6]
            + rng.normal(0, 0.15, (30, 3, 3)))
    lights = random_lights(rng)
    scene = scene_of(floor(2.0), soup, lights=lights, world=rng.uniform(0, 0.5, 3))
    # Points on the floor and on the soup's triangles (either side), with their normals.
    n_floor, n_soup = 120, 60
    p_floor, nrm_floor = on_floor(rng.uniform(-1.8, 1.8, n_floor), 0.0)
    p_floor[:, 1] = rng.uniform(-1.8, 1.8, n_floor)
    tri = scene.triangle_vertices[2 + rng.integers(0, 30, n_soup)].astype(np.float64)
    bary = rng.dirichlet([1, 1, 1], n_soup)
    p_soup = np.einsum("nk,nkd->nd", bary, tri)
    nrm_soup = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm_soup *= rng.choice([-1, 1], (n_soup, 1)) / np.linalg.norm(nrm_soup, axis=1,
                                                                   keepdims=True)
    p = np.concatenate([p_floor, p_soup]).astype(np.float32)
    n = np.concatenate([nrm_floor, nrm_soup]).astype(np.float32)
    soft = rng.uniform(size=lights.count) < 0.5
    settings = BakeSettings(use_direct=True, light_samples=16, world_samples=32)
    got = direct_light(runtime, scene, p, n, settings, soft_falloff=soft)
    want = direct_light_reference(scene, p, n, settings, soft_falloff=soft)
    assert want.max() > 0.1 and np.mean(want[:, 0] == 0) < 0.5
    # float32 on the device and float64 in numpy may disagree on a shadow ray that grazes an
    # edge: a few points may differ by a sample's weight, the rest must agree closely.
    err = np.abs(got - want).max(axis=1)
    close = err <= 1e-4 * want.max() + 1e-5 * want.max(axis=1)
    assert np.mean(close) >= 0.99, err[~close]
    assert np.all(err <= 0.1 * want.max())


# ---------------------------------------------------------------------------------------------
# Closed forms, unshadowed


@pytest.mark.parametrize("half_angle", [0.0, 0.05])
def test_sun_is_strength_cos_over_pi(runtime, half_angle):
    tilt = np.radians([0.0, 30.0, 60.0, 85.0, 95.0, 150.0])
    n = np.column_stack([np.sin(tilt), np.zeros_like(tilt), np.cos(tilt)]).astype(np.float32)
    p = np.zeros_like(n) + [0, 0, 1.0]
    scene = scene_of(floor(), lights=make_light(LIGHT_SUN, direction=(0, 0, -1), power=3.0,
                                                sun_half_angle=half_angle))
    got = run(runtime, scene, p, n)
    want = 3.0 * np.maximum(np.cos(tilt), 0) / PI
    np.testing.assert_allclose(got, np.repeat(want[:, None], 3, 1), rtol=1e-5, atol=1e-7)


def test_point_light_inverse_square_and_cosine(runtime):
    h, power = 1.5, 100.0
    p, n = on_floor([0.0, 0.3, 1.0, 2.5])
    scene = scene_of(floor(), lights=make_light(LIGHT_POINT, position=(0, 0, h), power=power))
    got = run(runtime, scene, p, n)[:, 0]
    d2 = p[:, 0].astype(np.float64) ** 2 + h * h
    np.testing.assert_allclose(got, power * (h / np.sqrt(d2)) / (4 * PI**2 * d2), rtol=1e-5)
    assert got[0] == pytest.approx(power / (4 * PI**2 * h * h), rel=1e-5)


def test_point_light_radius_keeps_the_unshadowed_value(runtime):
    h, r, power = 1.0, 0.3, 100.0
    p, n = on_floor([0.0, 0.4, 1.5])
    scene = scene_of(floor(), lights=make_light(LIGHT_POINT, position=(0, 0, h), power=power,
                                                radius=r))
    d2 = p[:, 0].astype(np.float64) ** 2 + h * h
    cosb = h / np.sqrt(d2)
    sphere = run(runtime, scene, p, n, soft_falloff=[False])[:, 0]
    np.testing.assert_allclose(sphere, power * cosb / (4 * PI**2 * d2), rtol=1e-5)
    # Blender's soft falloff: a disk facing the point, E = P cos / (4 pi (d^2 + r^2)).
    disk = run(runtime, scene, p, n, soft_falloff=[True])[:, 0]
    np.testing.assert_allclose(disk, power * cosb / (4 * PI**2 * (d2 + r * r)), rtol=1e-5)


@pytest.mark.parametrize("kind", [LIGHT_AREA_RECT, LIGHT_AREA_DISK])
@pytest.mark.parametrize("d", [1.0, 3.0])
def test_small_area_light_on_axis(runtime, kind, d):
    power, a = 100.0, 0.005
    light = make_light(kind, position=(0, 0, d), direction=(0, 0, -1), axis_u=(a, 0, 0),
                       axis_v=(0, a, 0), power=power)
    p, n = on_floor([0.0])
    got = run(runtime, scene_of(floor(), lights=light), p, n)[0, 0]
    assert got == pytest.approx(power / (PI**2 * d * d), rel=1e-4)


def rect_corner_form_factor(a, b, h):
    """Form factor from a differential area to a parallel a x b rectangle at height h with one
    corner above it (the classical closed form)."""
    x, y = a / h, b / h
    return (x / np.sqrt(1 + x * x) * np.arctan(y / np.sqrt(1 + x * x))
            + y / np.sqrt(1 + y * y) * np.arctan(x / np.sqrt(1 + y * y))) / (2 * PI)


def test_large_square_light_matches_exact_form_factor(runtime):
    half, h, power = 1.0, 0.5, 100.0
    light = make_light(LIGHT_AREA_RECT, position=(0, 0, h), direction=(0, 0, -1),
                       axis_u=(half, 0, 0), axis_v=(0, half, 0), power=power)
    xs = np.array([0.0, 0.4, 0.9, 1.6])
    p, n = on_floor(xs)
    got = run(runtime, scene_of(floor(), lights=light), p, n)[:, 0]
    radiance = power / (PI * (2 * half) ** 2)

    def corner(x, y):  # signed integral over [0, x] x [0, y] around the foot point
        return np.sign(x) * np.sign(y) * rect_corner_form_factor(abs(x), abs(y), h)

    def ff(x):  # inclusion-exclusion over the light's extent relative to the foot point
        x0, x1, y0, y1 = -half - x, half - x, -half, half
        return corner(x1, y1) - corner(x0, y1) - corner(x1, y0) + corner(x0, y0)

    want = np.array([radiance * ff(x) for x in xs])  # E / pi = L F
    np.testing.assert_allclose(got, want, rtol=2e-5)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_emissive_square_as_two_triangles_matches_the_form_factor(runtime, side):
    """A square emitter of radiance L made of two LIGHT_TRIANGLE lamps (emitters.py: power =
    L pi area), above the floor facing it (side 1) or facing away (-1: Cycles' emission is
    two-sided): E / pi = L F, the rectangle's exact form factor, on both sides alike; and the
    triangles, which lie in the BVH here, do not shadow themselves."""
    from addon.core.emitters import emitter_lights

    half, h, radiance = 1.0, 0.5, 2.0
    panel = quad((0, 0, h), (half, 0, 0), (0, -side * half, 0))  # normal -z (side 1) or +z
    tris = np.concatenate([floor(), panel]).astype(np.float32)
    scene = SceneArrays(tris, np.zeros_like(tris), np.array([0, 0, 1, 1], np.int32),
                        np.full((2, 3), 0.5, np.float32),
                        np.array([[0, 0, 0], [radiance] * 3], np.float32))
    lights = emitter_lights(scene)
    assert lights.count == 2 and np.all(lights.kind == LIGHT_TRIANGLE)
    assert np.allclose(lights.direction[:, 2], -side)
    np.testing.assert_allclose(lights.power[:, 0].sum(), radiance * PI * (2 * half) ** 2,
                               rtol=1e-6)
    xs = np.array([0.0, 0.4, 0.9, 1.6])
    p, n = on_floor(xs)
    lit = SceneArrays(tris, np.zeros_like(tris), scene.triangle_material,
                      scene.material_albedo, scene.material_emission, lights=lights)
    got = run(runtime, lit, p, n)[:, 0]

    def corner(x, y):
        return np.sign(x) * np.sign(y) * rect_corner_form_factor(abs(x), abs(y), h)

    want = np.array([radiance * (corner(half - x, half) - corner(-half - x, half)
                                 - corner(half - x, -half) + corner(-half - x, -half))
                     for x in xs])
    np.testing.assert_allclose(got, want, rtol=2e-5)


def test_triangle_light_is_shadowed_by_what_stands_between(runtime):
    """A blocker between an emissive triangle and the floor: the point under both is dark, one
    beside the blocker's shadow is not, kernel and twin alike."""
    light = triangle_light((-0.3, -0.3, 1.0), (0.6, 0, 0), (0, 0.6, 0), 50.0)
    blocker = quad((0, 0, 0.5), (0.4, 0, 0), (0, 0.4, 0))
    scene = scene_of(floor(), blocker, lights=light)
    p, n = on_floor([0.0, 1.5])
    got = run(runtime, scene, p, n)[:, 0]
    want = direct_light_reference(scene, p, n, BakeSettings(use_direct=True))[:, 0]
    assert got[0] == 0 and got[1] > 0
    np.testing.assert_allclose(got, want, rtol=1e-4)


def quadrature_irradiance(center, u, v, nl, shape, p, n, m=1500):
    """E / pi per unit radiance by brute-force midpoint quadrature over the light's surface."""
    s = (np.arange(m) + 0.5) / m * 2 - 1
    su, sv = np.meshgrid(s, s)
    keep = (su**2 + sv**2 <= 1) if shape == LIGHT_AREA_DISK else np.ones_like(su, bool)
    area = 4 * np.linalg.norm(np.cross(u, v)) / m**2  # each cell of the [-1, 1]^2 grid
    q = center + su[keep][:, None] * u + sv[keep][:, None] * v
    out = []
    for pi, ni in zip(p, n):
        dq = q - pi
        r2 = np.sum(dq * dq, axis=1)
        w = dq / np.sqrt(r2)[:, None]
        out.append(np.sum(np.maximum(w @ ni, 0) * np.maximum(-(w @ nl), 0) / r2) * area / PI)
    return np.array(out)


@pytest.mark.parametrize("kind", [LIGHT_AREA_RECT, LIGHT_AREA_DISK])
def test_big_close_area_light_on_tilted_receivers(runtime, kind):
    """Large light close to receivers whose tangent planes cut through it (horizon clipping)."""
    center, nl = np.array([0.2, 0.0, 0.6]), np.array([0.0, 0.3, -1.0]) / np.hypot(0.3, 1)
    u = np.array([1.0, 0.0, 0.0]) * 0.9
    v = np.cross(nl, u) / np.linalg.norm(np.cross(nl, u)) * 0.6
    power = 100.0
    area = 4 * 0.9 * 0.6 if kind == LIGHT_AREA_RECT else PI * 0.9 * 0.6
    light = make_light(kind, position=center, direction=nl, axis_u=u, axis_v=v, power=power)
    tilt = np.radians([0.0, 40.0, 70.0, 100.0])
    n = np.column_stack([np.sin(tilt), np.zeros_like(tilt), np.cos(tilt)])
    p = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [-0.2, 0.0, 0.1], [0.5, -0.3, 0.0]])
    got = run(runtime, scene_of(lights=light), p.astype(np.float32), n.astype(np.float32))
    want = power / (PI * area) * quadrature_irradiance(center, u, v, nl, kind, p, n)
    # The ellipse is an equal-area 32-gon in the closed form: ~1e-3; the rectangle is exact.
    rtol = 2e-3 if kind == LIGHT_AREA_DISK else 5e-4
    np.testing.assert_allclose(got[:, 0], want, rtol=rtol)


@pytest.mark.parametrize("h", [0.25, 1.0, 4.0])
def test_disk_light_matches_coaxial_disk_formula(runtime, h):
    a, power = 1.0, 100.0
    light = make_light(LIGHT_AREA_DISK, position=(0, 0, h), direction=(0, 0, -1),
                       axis_u=(a, 0, 0), axis_v=(0, a, 0), power=power)
    p, n = on_floor([0.0])
    got = run(runtime, scene_of(floor(), lights=light), p, n)[0, 0]
    radiance = power / (PI * PI * a * a)
    assert got == pytest.approx(radiance * a * a / (h * h + a * a), rel=1e-3)  # pi L a^2/.. / pi


def test_lights_below_the_tangent_plane_or_facing_away_give_zero(runtime):
    lights = Lights.concatenate([
        make_light(LIGHT_POINT, position=(0, 0, -1), power=100),
        make_light(LIGHT_SPOT, position=(0, 0, -1), direction=(0, 0, 1), power=100,
                   spot_cos_half=0.5),
        make_light(LIGHT_SUN, direction=(0, 0, 1), power=3),
        # Above the point but emitting upwards (area lights are one-sided).
        make_light(LIGHT_AREA_RECT, position=(0, 0, 1), direction=(0, 0, 1),
                   axis_u=(0.5, 0, 0), axis_v=(0, 0.5, 0), power=100),
        make_light(LIGHT_AREA_DISK, position=(0, 0, 1), direction=(0, 0, 1),
                   axis_u=(0.5, 0, 0), axis_v=(0, 0.5, 0), power=100),
    ])
    p, n = on_floor([0.0, 0.5])
    assert np.all(run(runtime, scene_of(lights=lights), p, n) == 0)


# ---------------------------------------------------------------------------------------------
# Spot cone


def test_spot_cone_full_inside_zero_outside_smoothstep_between(runtime):
    h, power, half, blend = 1.0, 100.0, np.radians(30.0), 0.3
    cos_half = np.cos(half)
    smooth = (1 - cos_half) * blend
    spot = make_light(LIGHT_SPOT, position=(0, 0, h), direction=(0, 0, -1), power=power,
                      spot_cos_half=cos_half, spot_smooth=smooth)
    xs = np.linspace(0.0, 1.0, 41)
    p, n = on_floor(xs)
    got = run(runtime, scene_of(floor(), lights=spot), p, n)[:, 0]
    d2 = xs**2 + h * h
    cos_axis = h / np.sqrt(d2)
    point = power * cos_axis / (4 * PI**2 * d2)
    f = np.clip((cos_axis - cos_half) / smooth, 0, 1)
    np.testing.assert_allclose(got, point * f * f * (3 - 2 * f), rtol=1e-4, atol=1e-7)
    inside = cos_axis >= cos_half + smooth
    outside = cos_axis <= cos_half
    blend_zone = ~inside & ~outside
    assert inside.sum() >= 5 and outside.sum() >= 5 and blend_zone.sum() >= 3
    np.testing.assert_allclose(got[inside], point[inside], rtol=1e-5)
    assert np.all(got[outside] == 0)
    assert np.all((got[blend_zone] > 0) & (got[blend_zone] < point[blend_zone]))


def test_soft_spot_is_exact_away_from_its_edge(runtime):
    h, power, r = 1.0, 100.0, 0.2
    spot = make_light(LIGHT_SPOT, position=(0, 0, h), direction=(0, 0, -1), power=power,
                      radius=r, spot_cos_half=np.cos(np.radians(40)), spot_smooth=0.02)
    xs = np.array([0.0, 0.1, 2.0, 2.5])  # two well inside, two well outside
    p, n = on_floor(xs)
    got = run(runtime, scene_of(floor(), lights=spot), p, n)[:, 0]
    d2 = xs**2 + h * h
    want = power * (h / np.sqrt(d2)) / (4 * PI**2 * (d2 + r * r))
    np.testing.assert_allclose(got[:2], want[:2], rtol=1e-5)
    assert np.all(got[2:] == 0)


# ---------------------------------------------------------------------------------------------
# Shadows


def test_hard_shadow_behind_a_blocker(runtime):
    h, power = 2.0, 100.0
    blocker = quad((0, 0, 1.0), (0.25, 0, 0), (0, 0.25, 0))  # shadow: |x|, |y| < 0.5
    lights = make_light(LIGHT_POINT, position=(0, 0, h), power=power)
    xs = np.array([0.0, 0.2, -0.4, 0.7, 1.2, -2.0])
    p, n = on_floor(xs)
    got = run(runtime, scene_of(floor(), blocker, lights=lights), p, n)[:, 0]
    d2 = xs**2 + h * h
    full = power * (h / np.sqrt(d2)) / (4 * PI**2 * d2)
    assert np.all(got[:3] == 0)
    np.testing.assert_allclose(got[3:], full[3:], rtol=1e-5)
    # A sun straight down: the shadow is the blocker's own footprint.
    sun = make_light(LIGHT_SUN, direction=(0, 0, -1), power=3)
    got = run(runtime, scene_of(floor(), blocker, lights=sun), *on_floor([0.0, 0.2, 0.3]))
    np.testing.assert_allclose(got[:, 0], [0, 0, 3 / PI], rtol=1e-6)


@pytest.mark.parametrize("light,soft_falloff", [
    (make_light(LIGHT_AREA_RECT, position=(0, 0, 2), direction=(0, 0, -1),
                axis_u=(0.5, 0, 0), axis_v=(0, 0.5, 0), power=100), True),
    (make_light(LIGHT_AREA_DISK, position=(0, 0, 2), direction=(0, 0, -1),
                axis_u=(0.5, 0, 0), axis_v=(0, 0.5, 0), power=100), True),
    (make_light(LIGHT_POINT, position=(0, 0, 2), power=100, radius=0.5), True),
    (make_light(LIGHT_POINT, position=(0, 0, 2), power=100, radius=0.5), False),
    (make_light(LIGHT_SPOT, position=(0, 0, 2), direction=(0, 0, -1), power=100, radius=0.5,
                spot_cos_half=0.2, spot_smooth=0.1), True),
    (make_light(LIGHT_SUN, direction=(0, 0, -1), power=3, sun_half_angle=0.4), True),
], ids=["rect", "disk", "point_disk", "point_sphere", "spot_disk", "sun_angle"])
def test_soft_shadow_penumbra_is_monotone(runtime, light, soft_falloff):
    """A blocker covering x < 0 at z = 1 half-way to the light: from umbra to full light."""
    blocker = quad((-5, 0, 1.0), (5, 0, 0), (0, 5, 0))
    xs = np.linspace(-1.2, 1.2, 49)
    p, n = on_floor(xs)
    shadowed = run(runtime, scene_of(floor(), blocker, lights=light), p, n,
                   light_samples=64, soft_falloff=[soft_falloff])[:, 0]
    lit = run(runtime, scene_of(floor(), lights=light), p, n, light_samples=64,
              soft_falloff=[soft_falloff])[:, 0]
    frac = shadowed / lit
    assert np.all(np.diff(frac) >= -0.03), np.round(frac, 3)
    assert frac[0] == 0 and frac[-1] == pytest.approx(1.0, abs=1e-6)
    # The penumbra is wide (about |x| < 0.5): values strictly between 0 and 1 near x = 0.
    mid = np.abs(xs) < 0.2
    assert np.all((frac[mid] > 0.05) & (frac[mid] < 0.95))
    assert abs(frac[len(xs) // 2] - 0.5) < 0.1


# ---------------------------------------------------------------------------------------------
# World


def closed_box(lo=(-1, -1, -1), hi=(1, 1, 1)) -> np.ndarray:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    faces = []
    for axis in range(3):
        for sign in (-1, 1):
            e = np.zeros(3)
            e[axis] = h[axis] * sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = h[(axis + 1) % 3]
            v = np.zeros(3)
            v[(axis + 2) % 3] = h[(axis + 2) % 3]
            faces.append(quad(c + e, u, v))
    return np.concatenate(faces)


def test_world_color_open_plane_and_closed_box(runtime):
    world = (0.2, 0.5, 1.0)
    p, n = on_floor([0.0, 0.7, -1.3])
    got = run(runtime, scene_of(floor(), world=world), p, n)
    np.testing.assert_allclose(got, np.tile(world, (3, 1)), rtol=1e-6)
    box = scene_of(closed_box(), world=world)
    p = np.float32([[0, 0, -1], [0.5, -0.5, -1], [0.9, 0.9, -1]])
    n = np.tile(np.float32([0, 0, 1]), (3, 1))
    assert np.all(run(runtime, box, p, n, world_samples=256) == 0)


def test_a_face_resting_on_a_one_sided_ground_sees_no_sky(runtime):
    """A box's bottom face lying on a one-sided ground plane is covered by it, as in Cycles,
    whose rays from the face meet the ground at once: rays from the offset origin would start
    under the ground and see the sky there (the suite's outdoor scene: 14.8% -> 1.9%). The
    ground under the face is covered by it the same way; a face 1 cm above the ground, or
    without the ground, is not."""
    world = (0.3, 0.4, 0.6)
    bottom = quad((0, 0, 0), (0.5, 0, 0), (0, -0.5, 0))  # faces -z
    assert np.cross(bottom[0, 1] - bottom[0, 0], bottom[0, 2] - bottom[0, 0])[2] < 0
    points = np.float32([[0.1, 0.2, 0.0], [-0.3, 0.05, 0.0], [0.45, -0.4, 0.0]])
    down = np.tile(np.float32([0, 0, -1]), (3, 1))
    up = -down
    resting = scene_of(floor(), bottom, world=world)
    np.testing.assert_array_equal(run(runtime, resting, points, down), 0)
    np.testing.assert_array_equal(run(runtime, resting, points, up), 0)
    settings = BakeSettings(use_direct=True)
    np.testing.assert_array_equal(direct_light_reference(resting, points, down, settings), 0)
    alone = scene_of(bottom, world=world)
    np.testing.assert_allclose(run(runtime, alone, points, down), np.tile(world, (3, 1)),
                               rtol=1e-6)
    lifted = scene_of(floor(), bottom + np.float32([0, 0, 0.01]), world=world)
    raised, over = points + np.float32([0, 0, 0.01]), points + np.float32([2.0, 0, 0])
    assert np.all(run(runtime, lifted, raised, down) == 0)  # the ground's front hides the sky
    got = run(runtime, lifted, over, up)
    np.testing.assert_allclose(got, direct_light_reference(lifted, over, up, settings),
                               rtol=1e-5)
    assert np.all(got > 0.5 * np.asarray(world))


def test_world_under_a_wide_roof_sees_the_cosine_weighted_opening(runtime):
    """A point under a disk-like square roof of half size a at height h sees the sky outside the
    roof: for a coaxial disk, the unoccluded cosine-weighted fraction is h^2 / (h^2 + a^2)."""
    a, h = 1.0, 1.0
    roof = np.concatenate([
        # a 64-gon fan approximating a disk of radius a (cheap, and close to the disk formula)
        np.array([[[0, 0, h], [a * np.cos(t0), a * np.sin(t0), h], [a * np.cos(t1),
                  a * np.sin(t1), h]] for t0, t1 in zip(np.linspace(0, 2 * PI, 65)[:-1],
                                                           np.linspace(0, 2 * PI, 65)[1:])]),
    ])
    scene = scene_of(floor(), roof, world=(1, 1, 1))
    p, n = on_floor([0.0])
    got = run(runtime, scene, p, n, world_samples=1024)[0, 0]
    assert got == pytest.approx(h * h / (h * h + a * a), abs=0.01)


# ---------------------------------------------------------------------------------------------
# Batches, cancel, input checks


def test_batches_do_not_change_results_and_cancel_stops(runtime):
    rng = np.random.default_rng(7)
    scene = scene_of(floor(2), quad((0, 0, 1), (0.3, 0, 0), (0, 0.3, 0)),
                     lights=random_lights(rng), world=(0.1, 0.1, 0.1))
    p, n = on_floor(rng.uniform(-1.5, 1.5, 100))
    whole = run(runtime, scene, p, n)
    calls = []
    batched = run(runtime, scene, p, n, batch_points=7,
                  cancel=lambda: calls.append(1) and False)
    np.testing.assert_array_equal(whole, batched)
    assert len(calls) == 15
    with pytest.raises(BakeCancelled):
        run(runtime, scene, p, n, batch_points=7, cancel=lambda: True)


def test_input_checks(runtime):
    scene = scene_of(floor(), lights=make_light(LIGHT_POINT, position=(0, 0, 1)))
    assert run(runtime, scene, np.zeros((0, 3)), np.zeros((0, 3))).shape == (0, 3)
    with pytest.raises(ValueError, match="position"):
        run(runtime, scene, np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="normal"):
        run(runtime, scene, np.zeros((4, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="normal"):
        run(runtime, scene, np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="soft_falloff"):
        run(runtime, scene, *on_floor([0.0]), soft_falloff=[True, False])


def test_no_lights_and_black_world_is_zero(runtime):
    p, n = on_floor([0.0, 1.0])
    assert np.all(run(runtime, scene_of(floor()), p, n) == 0)


def test_direct_program_builds_once(runtime):
    k1 = runtime.kernel("direct.cl", "direct_light", kernel_defines())
    run(runtime, scene_of(floor(), lights=make_light(LIGHT_SUN, power=1)), *on_floor([0.0]))
    assert runtime.kernel("direct.cl", "direct_light", kernel_defines()) is k1
    assert isinstance(k1, cl.Kernel)
