"""Validation at the engine's entry points (STYLE.md 2: messages name the argument).

SceneArrays, Lights, Receivers and BakeSettings reject wrong shapes, non-finite values and
out-of-range values with a ValueError whose message names the offending argument; `bake()`
rejects wrong argument types before touching a device; `.npz` files round-trip exactly. A
hypothesis property test pushes random triangle soups through surfels and the cluster tree.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from addon.core.bake import bake
from addon.core.cluster_tree import build_cluster_tree
from addon.core.records import NODE_DTYPE
from addon.core.scene import (
    LIGHT_AREA_RECT,
    LIGHT_POINT,
    LIGHT_SPOT,
    Lights,
    Receivers,
    SceneArrays,
    make_light,
)
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels

T = 4  # triangles of the valid scene
M = 2  # materials


def scene_kwargs() -> dict:
    """Arguments of a small valid scene (4 triangles, 2 materials, 2 objects, 3 lights)."""
    rng = np.random.default_rng(0)
    tv = rng.uniform(-1, 1, (T, 3, 3))
    n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    lights = Lights.concatenate([
        make_light(LIGHT_POINT, position=(0, 0, 2), power=(10, 20, 30), radius=0.1, name="Lamp"),
        make_light(LIGHT_SPOT, position=(1, 0, 2), spot_cos_half=0.8, spot_smooth=0.05),
        make_light(LIGHT_AREA_RECT, position=(0, 1, 2), axis_u=(0.5, 0, 0), axis_v=(0, 0.25, 0),
                   power=(5, 5, 5), name="Würfel-Licht"),
    ])
    return dict(
        triangle_vertices=tv, triangle_normals=np.repeat(n[:, None], 3, axis=1),
        triangle_material=np.array([0, 1, 1, 0]), material_albedo=[[0.8, 0.5, 0.2], [1, 1, 1]],
        material_emission=[[0, 0, 0], [3.5, 2, 0]], lights=lights, world_color=[0.1, 0.2, 0.3],
        triangle_object=np.array([0, 0, 1, 1]), object_names=("Cube", "Plane.001"),
        material_names=("Red", "Lamp shade"))


def _with(key, transform):
    def make():
        kw = scene_kwargs()
        kw[key] = transform(np.array(kw[key], np.float64) if key != "lights" else kw[key])
        return kw
    return make


def _set(key, index, value):
    def f(a):
        a = a.copy()
        a[index] = value
        return a
    return _with(key, f)


SCENE_CASES = {
    "vertices_2d": ("triangle_vertices", _with("triangle_vertices", lambda a: a[:, :, 0])),
    "vertices_xy": ("triangle_vertices", _with("triangle_vertices", lambda a: a[:, :, :2])),
    "vertices_flat": ("triangle_vertices", _with("triangle_vertices", lambda a: a.reshape(-1, 3))),
    "normals_count": ("triangle_normals", _with("triangle_normals", lambda a: a[:-1])),
    "normals_shape": ("triangle_normals", _with("triangle_normals", lambda a: a[:, :2])),
    "material_count": ("triangle_material", _with("triangle_material", lambda a: a[:-1])),
    "material_2d": ("triangle_material", _with("triangle_material", lambda a: a[:, None])),
    "albedo_rgba": ("material_albedo", _with("material_albedo",
                                             lambda a: np.pad(a, ((0, 0), (0, 1))))),
    "emission_count": ("material_emission", _with("material_emission",
                                                  lambda a: np.vstack([a, a]))),
    "world_rgba": ("world_color", _with("world_color", lambda a: np.append(a, 1))),
    "object_count": ("triangle_object", _with("triangle_object", lambda a: a[:-1])),
    "vertices_nan": ("triangle_vertices", _set("triangle_vertices", (1, 2, 0), np.nan)),
    "vertices_inf": ("triangle_vertices", _set("triangle_vertices", (0, 0, 0), np.inf)),
    "normals_nan": ("triangle_normals", _set("triangle_normals", (3, 1, 2), np.nan)),
    "normals_inf": ("triangle_normals", _set("triangle_normals", (2, 1, 0), -np.inf)),
    "albedo_nan": ("material_albedo", _set("material_albedo", (1, 1), np.nan)),
    "emission_inf": ("material_emission", _set("material_emission", (0, 2), np.inf)),
    "world_nan": ("world_color", _set("world_color", 0, np.nan)),
    "albedo_above_1": ("material_albedo", _set("material_albedo", (0, 0), 1.01)),
    "albedo_negative": ("material_albedo", _set("material_albedo", (1, 2), -0.01)),
    "emission_negative": ("material_emission", _set("material_emission", (1, 0), -1)),
    "world_negative": ("world_color", _set("world_color", 2, -0.5)),
    "material_index_negative": ("triangle_material", _set("triangle_material", 2, -1)),
    "material_index_too_big": ("triangle_material", _set("triangle_material", 1, M)),
    "object_index_too_big": ("triangle_object", _set("triangle_object", 3, 2)),
    "object_index_negative": ("triangle_object", _set("triangle_object", 0, -1)),
    "lights_not_a_table": ("lights", _with("lights", lambda lt: [lt])),
}


@pytest.mark.parametrize("case", list(SCENE_CASES))
def test_scene_arrays_reject_bad_input(case):
    """Each bad field raises ValueError naming that field."""
    name, make = SCENE_CASES[case]
    with pytest.raises(ValueError) as exc:
        SceneArrays(**make())
    assert name in str(exc.value), str(exc.value)


def test_scene_arrays_accept_and_normalize_valid_input():
    """The valid scene is accepted; arrays become C-contiguous with the documented dtypes."""
    s = SceneArrays(**scene_kwargs())
    assert s.triangle_count == T
    for key, dtype in [("triangle_vertices", np.float32), ("triangle_normals", np.float32),
                       ("triangle_material", np.int32), ("material_albedo", np.float32),
                       ("material_emission", np.float32), ("world_color", np.float32),
                       ("triangle_object", np.int32)]:
        arr = getattr(s, key)
        assert arr.dtype == dtype and arr.flags.c_contiguous, key
    default = SceneArrays(*(scene_kwargs()[k] for k in ("triangle_vertices", "triangle_normals",
                                                        "triangle_material", "material_albedo",
                                                        "material_emission")))
    assert default.object_names == ("object0",) and default.lights.count == 0
    assert default.material_names == ("material0", "material1")


def _light_kwargs() -> dict:
    lt = scene_kwargs()["lights"]
    return {f.name: getattr(lt, f.name) for f in dataclasses.fields(Lights)}


def _light_case(key, transform):
    def make():
        kw = _light_kwargs()
        kw[key] = transform(np.array(kw[key], np.float64) if key != "name" else kw[key])
        return kw
    return make


def _light_set(key, index, value):
    def f(a):
        a = a.copy()
        a[index] = value
        return a
    return _light_case(key, f)


LIGHT_CASES = {
    "position_shape": ("Lights.position", _light_case("position", lambda a: a[:, :2])),
    "direction_count": ("Lights.direction", _light_case("direction", lambda a: a[:-1])),
    "axis_u_shape": ("Lights.axis_u", _light_case("axis_u", lambda a: a[:, 0])),
    "axis_v_count": ("Lights.axis_v", _light_case("axis_v", lambda a: np.vstack([a, a]))),
    "power_shape": ("Lights.power", _light_case("power", lambda a: a[:, :1])),
    "radius_2d": ("Lights.radius", _light_case("radius", lambda a: a[:, None])),
    "spot_cos_count": ("Lights.spot_cos_half", _light_case("spot_cos_half", lambda a: a[:1])),
    "spot_smooth_count": ("Lights.spot_smooth", _light_case("spot_smooth", lambda a: a[:2])),
    "sun_angle_count": ("Lights.sun_half_angle", _light_case("sun_half_angle",
                                                             lambda a: np.append(a, 0))),
    "position_nan": ("Lights.position", _light_set("position", (0, 1), np.nan)),
    "direction_inf": ("Lights.direction", _light_set("direction", (2, 2), np.inf)),
    "power_nan": ("Lights.power", _light_set("power", (1, 0), np.nan)),
    "radius_inf": ("Lights.radius", _light_set("radius", 0, np.inf)),
    "axis_u_nan": ("Lights.axis_u", _light_set("axis_u", (2, 0), np.nan)),
    "kind_unknown": ("Lights.kind", _light_set("kind", 1, 7)),
    "kind_negative": ("Lights.kind", _light_set("kind", 0, -1)),
    "power_negative": ("Lights.power", _light_set("power", (2, 1), -1)),
    "radius_negative": ("Lights.radius", _light_set("radius", 0, -0.1)),
    "name_count": ("Lights.name", _light_case("name", lambda n: n[:2])),
}


@pytest.mark.parametrize("case", list(LIGHT_CASES))
def test_lights_reject_bad_input(case):
    """Each bad light field raises ValueError naming Lights.<field>."""
    name, make = LIGHT_CASES[case]
    with pytest.raises(ValueError) as exc:
        Lights(**make())
    assert name in str(exc.value), str(exc.value)


def _receiver_case(key, transform):
    def make():
        rng = np.random.default_rng(1)
        kw = dict(position=rng.normal(size=(5, 3)), normal=np.tile([0, 0, 1.0], (5, 1)),
                  albedo=np.full((5, 3), 0.5), inset=rng.normal(size=(5, 3)))
        kw[key] = transform(kw[key].copy())
        return kw
    return make


def _nan_at(index):
    def f(a):
        a[index] = np.nan
        return a
    return f


RECEIVER_CASES = {
    "position_shape": ("Receivers.position", _receiver_case("position", lambda a: a[:, :2])),
    "position_1d": ("Receivers.position", _receiver_case("position", lambda a: a.reshape(-1))),
    "normal_count": ("Receivers.normal", _receiver_case("normal", lambda a: a[:-1])),
    "albedo_shape": ("Receivers.albedo", _receiver_case("albedo", lambda a: a[:, :1])),
    "inset_count": ("Receivers.inset", _receiver_case("inset", lambda a: a[:3])),
    "position_nan": ("Receivers.position", _receiver_case("position", _nan_at((2, 1)))),
    "normal_nan": ("Receivers.normal", _receiver_case("normal", _nan_at((0, 2)))),
    "albedo_nan": ("Receivers.albedo", _receiver_case("albedo", _nan_at((4, 0)))),
    "inset_nan": ("Receivers.inset", _receiver_case("inset", _nan_at((1, 1)))),
    "position_inf": ("Receivers.position", _receiver_case(
        "position", lambda a: np.where(np.arange(15).reshape(5, 3) == 4, np.inf, a))),
}


@pytest.mark.parametrize("case", list(RECEIVER_CASES))
def test_receivers_reject_bad_input(case):
    """Each bad receiver field raises ValueError naming Receivers.<field>."""
    name, make = RECEIVER_CASES[case]
    with pytest.raises(ValueError) as exc:
        Receivers(**make())
    assert name in str(exc.value), str(exc.value)


SETTINGS_CASES = [
    ("bounces", 0), ("bounces", 9), ("bounces", 1.5), ("bounces", True), ("bounces", "2"),
    ("bounces", None), ("raster_resolution", 7), ("raster_resolution", 2),
    ("raster_resolution", 34), ("raster_resolution", 8.5), ("max_solid_angle", 0),
    ("max_solid_angle", -0.03), ("max_solid_angle", 1.5), ("max_solid_angle", float("nan")),
    ("surfel_budget", 0), ("surfel_budget", 15), ("surfel_budget", 1000.5),
    ("surfel_budget", 10**9), ("surfel_size", -0.1), ("surfel_size", float("nan")),
    ("surfel_size", float("inf")), ("light_samples", 0), ("light_samples", 1025),
    ("world_samples", 0), ("world_samples", 4097), ("use_direct", 1), ("use_indirect", 0),
    ("use_color", "yes"), ("use_direct", None), ("use_indirect", np.bool_(True)),
]


@pytest.mark.parametrize(("name", "value"), SETTINGS_CASES,
                         ids=[f"{n}={v!r}" for n, v in SETTINGS_CASES])
def test_settings_reject_bad_values(name, value):
    """Out-of-range, wrongly typed or non-finite settings raise ValueError naming the field."""
    with pytest.raises(ValueError) as exc:
        BakeSettings(**{name: value})
    assert name in str(exc.value), str(exc.value)


def test_settings_reject_all_passes_off():
    """Direct, indirect and color all off: nothing to bake; the message names the passes."""
    with pytest.raises(ValueError) as exc:
        BakeSettings(use_direct=False, use_indirect=False, use_color=False)
    for name in ("use_direct", "use_indirect", "use_color"):
        assert name in str(exc.value)


@pytest.mark.parametrize("kwargs", [
    dict(bounces=1), dict(bounces=8), dict(raster_resolution=4), dict(raster_resolution=32),
    dict(max_solid_angle=1e-4), dict(max_solid_angle=1.0), dict(surfel_budget=16),
    dict(surfel_size=0.0), dict(surfel_size=0.25), dict(use_color=True, use_indirect=False),
    dict(use_direct=True, use_indirect=False), dict(light_samples=1024), dict(world_samples=1),
])
def test_settings_accept_boundary_values(kwargs):
    """The documented limits themselves are valid."""
    s = BakeSettings(**kwargs)
    for key, value in kwargs.items():
        assert getattr(s, key) == value


def test_settings_accept_float32_rounded_limits():
    """Blender stores float properties in float32: the Max Solid Angle slider at its minimum
    hands over 9.9999997e-05 (issue 14: refused as out of range)."""
    slider_min = float(np.float32(1e-4))
    assert slider_min < 1e-4
    assert BakeSettings(max_solid_angle=slider_min).max_solid_angle == slider_min
    with pytest.raises(ValueError):
        BakeSettings(max_solid_angle=0.99e-4)


def _empty_receivers() -> Receivers:
    z = np.zeros((0, 3))
    return Receivers(z, z, z)


@pytest.mark.parametrize(("arg", "bad"), [
    ("scene", "scene.npz"), ("scene", None), ("receivers", np.zeros((3, 3))),
    ("receivers", None), ("settings", {"bounces": 2}), ("settings", "fast"),
    ("settings", dict), ("settings", 3),
])
def test_bake_rejects_wrong_argument_types(arg, bad):
    """bake() checks its argument types before any device work; the message names the arg."""
    kw = dict(scene=SceneArrays(**scene_kwargs()), receivers=_empty_receivers(),
              settings=BakeSettings())
    kw[arg] = bad
    with pytest.raises(ValueError) as exc:
        bake(kw["scene"], kw["receivers"], kw["settings"])
    assert arg in str(exc.value), str(exc.value)


@pytest.mark.parametrize("bad", [{}, 0, "", False, []], ids=repr)
def test_bake_rejects_falsy_wrong_settings(bad):
    """A falsy settings value of the wrong type is rejected too (only None means defaults)."""
    with pytest.raises(ValueError, match="settings"):
        bake(SceneArrays(**scene_kwargs()), _empty_receivers(), bad)


def test_bake_with_no_receivers_needs_no_device():
    """Zero receivers: an empty result, without opening an OpenCL device."""
    result = bake(SceneArrays(**scene_kwargs()), _empty_receivers(), None, device="no-such")
    assert result.rgb.shape == (0, 3)


def _assert_scenes_equal(a: SceneArrays, b: SceneArrays) -> None:
    for f in dataclasses.fields(SceneArrays):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "lights":
            for g in dataclasses.fields(Lights):
                u, v = getattr(x, g.name), getattr(y, g.name)
                if isinstance(u, np.ndarray):
                    assert u.dtype == v.dtype and u.shape == v.shape, g.name
                    np.testing.assert_array_equal(u, v, err_msg=g.name)
                else:
                    assert u == v, g.name
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


def test_npz_round_trip_is_exact(tmp_path):
    """save_npz then load_npz gives bit-identical arrays, the same dtypes and the same names
    (unicode included), lights and all."""
    scene = SceneArrays(**scene_kwargs())
    path = tmp_path / "scene.npz"
    scene.save_npz(path)
    _assert_scenes_equal(scene, SceneArrays.load_npz(path))


def test_npz_round_trip_empty_scene(tmp_path):
    """An empty scene without lights round-trips too."""
    z33 = np.zeros((0, 3, 3))
    scene = SceneArrays(z33, z33, np.zeros(0, np.int32), np.zeros((0, 3)), np.zeros((0, 3)))
    path = tmp_path / "empty.npz"
    scene.save_npz(path)
    _assert_scenes_equal(scene, SceneArrays.load_npz(path))


# Lattice coordinates (multiples of 1/16, scaled) keep triangle areas either 0 or far above
# float32 underflow, so "area conserved" is a meaningful relative check.
_coord = st.integers(-48, 48)
_triangle = st.lists(_coord, min_size=9, max_size=9)
_rgb01 = st.tuples(*[st.floats(0, 1)] * 3)
_rgb_emit = st.tuples(*[st.floats(0, 50)] * 3)


@st.composite
def triangle_soups(draw):
    count = draw(st.integers(1, 30))
    scale = draw(st.sampled_from([1e-2, 1.0, 37.0]))
    tv = np.array(draw(st.lists(_triangle, min_size=count, max_size=count)), np.float64)
    tv = tv.reshape(count, 3, 3) / 16 * scale
    m = draw(st.integers(1, 3))
    albedo = draw(st.lists(_rgb01, min_size=m, max_size=m))
    emission = draw(st.lists(_rgb_emit, min_size=m, max_size=m))
    mat = draw(st.lists(st.integers(0, m - 1), min_size=count, max_size=count))
    obj = draw(st.lists(st.integers(0, 2), min_size=count, max_size=count))
    flip = np.array(draw(st.lists(st.booleans(), min_size=count, max_size=count)))
    n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    n[flip] *= -1  # shading normals need not follow the winding
    scene = SceneArrays(tv, np.repeat(n[:, None], 3, axis=1), mat, albedo, emission,
                        triangle_object=obj, object_names=("a", "b", "c"))
    budget = draw(st.sampled_from([16, 100, 1000]))
    return scene, budget


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(triangle_soups())
def test_random_soups_through_surfels_and_tree(case):
    """Random triangle soups never crash make_surfels + build_cluster_tree, give finite values,
    albedo in [0, 1], emission >= 0, unit normals, and conserve area per object."""
    scene, budget = case
    surfels = make_surfels(scene, BakeSettings(surfel_budget=budget))
    area = scene.triangle_area()
    if area.sum() == 0:
        assert surfels.count == 0
        with pytest.raises(ValueError, match="no surfels"):
            build_cluster_tree(surfels)
        return
    for key in ("position", "normal", "area", "albedo", "emission"):
        assert np.all(np.isfinite(getattr(surfels, key))), key
    assert np.all(surfels.area > 0)
    assert np.all((surfels.albedo >= 0) & (surfels.albedo <= 1)) and np.all(surfels.emission >= 0)
    np.testing.assert_allclose(np.linalg.norm(surfels.normal, axis=1), 1, atol=1e-5)
    obj = scene.triangle_object
    want = np.bincount(obj, weights=area, minlength=3)
    got = np.bincount(obj[surfels.triangle], weights=surfels.area.astype(np.float64), minlength=3)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7 * area.sum())
    assert np.all(area[surfels.triangle] > 0)

    tree = build_cluster_tree(surfels)
    for key in NODE_DTYPE.names:
        assert np.all(np.isfinite(tree.nodes[key])), key
    assert tree.nodes["surfel_count"][0] == surfels.count
    assert np.array_equal(np.sort(tree.surfel_order), np.arange(surfels.count))
    power = tree.node_power(surfels.emission + surfels.albedo)
    assert np.all(np.isfinite(power))
    root_area = tree.nodes["sh_area"][0, 0] / (np.pi * 0.28209479177387814)
    assert root_area == pytest.approx(area.sum(), rel=1e-5)


def test_scene_refuses_emission_beyond_float32_sums():
    """Emitters above MAX_EMISSION overflow the engine's sums (issue 14: 1e22 baked 0): a
    script calling the core gets the limit and the fix; the limit itself is fine."""
    from addon.core.scene import MAX_EMISSION

    kw = scene_kwargs()
    SceneArrays(**{**kw, "material_emission": np.full_like(kw["material_albedo"],
                                                            MAX_EMISSION)})
    with pytest.raises(ValueError) as exc:
        SceneArrays(**{**kw, "material_emission": np.full_like(kw["material_albedo"], 1e22)})
    assert "material_emission" in str(exc.value) and "scale the emission down" in str(exc.value)


@pytest.mark.parametrize(("name", "bad"), [
    ("target", "TEXTURES"), ("attribute_domain", "FACE"), ("image_depth", "8"),
    ("image_size", 4), ("image_size", 32768), ("margin", -1), ("attribute_name", ""),
    ("attribute_name", "x" * 64), ("overwrite", 1), ("selected_only", "yes"),
])
def test_output_settings_name_the_bad_field(name, bad):
    """OutputSettings (the Blender edge's half) is validated once, in its dataclass."""
    from addon.core.settings import OutputSettings

    OutputSettings()  # the defaults are valid
    with pytest.raises(ValueError) as exc:
        OutputSettings(**{name: bad})
    assert name in str(exc.value), str(exc.value)
