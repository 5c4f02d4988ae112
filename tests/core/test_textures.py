"""Image sampling and textured albedo (addon/core/textures.py), against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.scene import SceneArrays
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels
from addon.core.textures import (
    SOURCE_COLOR_ATTRIBUTE,
    SOURCE_CONSTANT,
    AlbedoMaps,
    Texture,
    srgb_to_linear,
)


def _ramp(w=4, h=2) -> np.ndarray:
    """pixels[y, x] = (x, y, x + 10 y)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    return np.stack([x, y, x + 10 * y], axis=2)


def _centers(x, y, w=4, h=2):
    return np.column_stack([(np.asarray(x) + 0.5) / w, (np.asarray(y) + 0.5) / h])


def test_srgb_decode_matches_the_standard():
    np.testing.assert_allclose(srgb_to_linear([0.0, 0.04045, 0.5, 1.0]),
                               [0.0, 0.04045 / 12.92, 0.21404114, 1.0], rtol=1e-5)


@pytest.mark.parametrize("interpolation", ["Closest", "Linear", "Cubic"])
def test_texel_centers_return_texels_for_closest_and_linear(interpolation):
    tex = Texture(_ramp(), interpolation, "EXTEND")
    got = tex.sample(_centers([0, 1, 3, 2], [0, 1, 1, 0]))
    if interpolation == "Cubic":  # a B-spline smooths, but reproduces a linear ramp inside
        np.testing.assert_allclose(got[1, 0], 1.0, atol=1e-6)
    else:
        np.testing.assert_allclose(got, _ramp()[[0, 1, 1, 0], [0, 1, 3, 2]], atol=1e-6)


def test_linear_interpolates_between_centers_and_extensions_differ_outside():
    px = _ramp()
    lin = Texture(px, "Linear", "REPEAT")
    np.testing.assert_allclose(lin.sample([[1.0 / 4, 0.25]])[0, 0], 0.5, atol=1e-6)
    uv = np.array([[0.3, 0.25], [1.3, 0.25], [-0.7, 1.25]])
    rep = lin.sample(uv)
    np.testing.assert_allclose(rep[1], rep[0], atol=1e-6)
    np.testing.assert_allclose(rep[2], rep[0], atol=1e-6)
    outside = np.array([[1.5, 0.25]])
    np.testing.assert_allclose(Texture(px, "Linear", "EXTEND").sample(outside)[0], px[0, 3])
    np.testing.assert_allclose(Texture(px, "Linear", "CLIP").sample(outside)[0], 0.0)
    mirror = Texture(px, "Closest", "MIRROR")
    np.testing.assert_allclose(mirror.sample([[1.1, 0.25]])[0], px[0, 3])  # mirrored x = 3
    np.testing.assert_allclose(mirror.sample([[-0.1, 0.25]])[0], px[0, 0])


def test_bad_textures_are_clear_errors():
    with pytest.raises(ValueError, match="interpolation"):
        Texture(_ramp(), "Bogus")
    with pytest.raises(ValueError, match="extension"):
        Texture(_ramp(), "Linear", "WRAP")
    with pytest.raises(ValueError, match="NaN"):
        Texture(np.full((2, 2, 3), np.nan))


def _plane_scene(maps_for):
    """A 1 x 1 plane in z = 0 made of two triangles whose UV equals (x, y)."""
    uv = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], np.float32)
    tv = np.concatenate([uv, np.zeros((2, 3, 1), np.float32)], axis=2)
    tn = np.tile(np.float32([0, 0, 1]), (2, 3, 1))
    maps = maps_for(uv)
    return SceneArrays(tv, tn, np.zeros(2, np.int32), np.full((1, 3), 0.5, np.float32),
                       np.zeros((1, 3), np.float32), albedo_maps=maps)


def test_gain_bias_and_clip_shape_the_albedo():
    def maps(uv):
        tex = Texture(np.full((2, 2, 3), 0.5, np.float32))
        return AlbedoMaps((tex,), [0], [[2.0, 1.0, 0.5]], [[0.1, 0.0, 0.0]], uv,
                          np.zeros((2, 3, 3)))
    scene = _plane_scene(maps)
    got = scene.albedo_at([0, 1], [[1 / 3] * 3] * 2)
    np.testing.assert_allclose(got, [[1.0, 0.5, 0.25]] * 2, atol=1e-6)  # 1.1 clipped to 1


def test_color_attribute_source_interpolates_corner_colors():
    def maps(uv):
        color = np.zeros((2, 3, 3), np.float32)
        color[0, 1] = (1.0, 0.0, 0.0)
        return AlbedoMaps((), [SOURCE_COLOR_ATTRIBUTE], [[1, 1, 1]], [[0, 0, 0]], uv, color)
    scene = _plane_scene(maps)
    got = scene.albedo_at([0], [[0.5, 0.5, 0.0]])
    np.testing.assert_allclose(got, [[0.5, 0.0, 0.0]], atol=1e-6)
    with pytest.raises(ValueError, match="material_source"):
        AlbedoMaps((), [3], [[1, 1, 1]], [[0, 0, 0]], np.zeros((2, 3, 2)), np.zeros((2, 3, 3)))


def test_surfels_carry_the_texture_mean_over_what_they_cover():
    checker = np.zeros((8, 8, 3), np.float32)
    yy, xx = np.mgrid[0:8, 0:8]
    checker[(xx + yy) % 2 == 0] = (0.9, 0.2, 0.1)
    checker[(xx + yy) % 2 == 1] = (0.1, 0.7, 0.3)

    def maps(uv):
        tex = Texture(checker, "Closest", "REPEAT")
        return AlbedoMaps((tex,), [0], [[1, 1, 1]], [[0, 0, 0]], uv, np.zeros((2, 3, 3)))
    scene = _plane_scene(maps)
    surfels = make_surfels(scene, BakeSettings(surfel_budget=2000))
    mean = (surfels.albedo * surfels.area[:, None]).sum(0) / surfels.area.sum()
    np.testing.assert_allclose(mean, checker.reshape(-1, 3).mean(0), atol=0.02)
    # Surfels are smaller than a checker cell: their colors are the two cell colors, mostly.
    near = np.minimum(np.abs(surfels.albedo[:, 0] - 0.9), np.abs(surfels.albedo[:, 0] - 0.1))
    assert np.mean(near < 0.05) > 0.6
    # Without maps, the constant albedo.
    plain = make_surfels(_plane_scene(lambda uv: None), BakeSettings(surfel_budget=200))
    np.testing.assert_allclose(plain.albedo, 0.5)


def test_maps_survive_the_npz_round_trip(tmp_path):
    def maps(uv):
        tex = Texture(_ramp(), "Cubic", "MIRROR", "ramp")
        return AlbedoMaps((tex,), [0], [[1, 1, 1]], [[0, 0, 0]], uv, np.zeros((2, 3, 3)))
    scene = _plane_scene(maps)
    scene.save_npz(tmp_path / "s.npz")
    back = SceneArrays.load_npz(tmp_path / "s.npz")
    assert back.albedo_maps.textures[0].interpolation == "Cubic"
    assert back.albedo_maps.textures[0].name == "ramp"
    np.testing.assert_array_equal(back.albedo_maps.textures[0].pixels, _ramp())
    bary = [[0.2, 0.3, 0.5]]
    np.testing.assert_array_equal(back.albedo_at([1], bary), scene.albedo_at([1], bary))
    plain = _plane_scene(lambda uv: None)
    plain.save_npz(tmp_path / "p.npz")
    assert SceneArrays.load_npz(tmp_path / "p.npz").albedo_maps is None
    assert SOURCE_CONSTANT == -1
