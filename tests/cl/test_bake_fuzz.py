"""Property-based bake: random triangle soups, lights and settings through `bake()` never crash
and give finite, non-negative values for every receiver (issue 6, item 7)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from addon.core.bake import bake
from addon.core.errors import PbgiError
from addon.core.scene import (
    LIGHT_AREA_DISK,
    LIGHT_AREA_RECT,
    LIGHT_POINT,
    LIGHT_SPOT,
    LIGHT_SUN,
    Lights,
    Receivers,
    SceneArrays,
    make_light,
)
from addon.core.settings import BakeSettings

coord = st.floats(-3, 3, allow_nan=False, width=32)
unit = st.floats(0, 1, allow_nan=False, width=32)


@st.composite
def scenes(draw):
    n = draw(st.integers(1, 24))
    tv = np.array(draw(st.lists(st.lists(st.lists(coord, min_size=3, max_size=3), min_size=3,
                                         max_size=3), min_size=n, max_size=n)), np.float64)
    if draw(st.booleans()):  # sometimes degenerate: a repeated corner
        tv[0, 2] = tv[0, 1]
    nrm = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = np.where(length > 0, nrm / np.maximum(length, 1e-30), [0.0, 0.0, 1.0])
    m = draw(st.integers(1, 3))
    albedo = np.array(draw(st.lists(st.lists(unit, min_size=3, max_size=3), min_size=m,
                                    max_size=m)))
    emission = np.array(draw(st.lists(st.lists(st.floats(0, 5, width=32), min_size=3,
                                               max_size=3), min_size=m, max_size=m)))
    mat = np.array(draw(st.lists(st.integers(0, m - 1), min_size=n, max_size=n)), np.int32)
    lights = []
    for kind in draw(st.lists(st.sampled_from([LIGHT_POINT, LIGHT_SPOT, LIGHT_SUN,
                                               LIGHT_AREA_RECT, LIGHT_AREA_DISK]), max_size=3)):
        pos = draw(st.lists(coord, min_size=3, max_size=3))
        d = np.array(draw(st.lists(coord, min_size=3, max_size=3))) + [0, 0, -0.1]
        lights.append(make_light(kind, position=pos, direction=d,
                                 axis_u=(draw(unit) + 0.01, 0, 0), axis_v=(0, draw(unit) + 0.01, 0),
                                 power=draw(st.floats(0, 500, width=32)),
                                 radius=draw(st.floats(0, 0.5, width=32)),
                                 spot_cos_half=np.cos(draw(st.floats(0.05, 1.5))),
                                 spot_smooth=draw(st.floats(0, 0.5)),
                                 sun_half_angle=draw(st.floats(0, 0.2)),
                                 soft_falloff=draw(st.booleans())))
    scene = SceneArrays(tv, np.repeat(nrm[:, None], 3, 1), mat, albedo, emission,
                        Lights.concatenate(lights), world_color=[draw(unit)] * 3)
    k = draw(st.integers(1, 12))
    pick = np.array(draw(st.lists(st.integers(0, n - 1), min_size=k, max_size=k)))
    receivers = Receivers(tv[pick].mean(axis=1), nrm[pick], albedo[mat[pick]])
    options = BakeSettings(
        use_direct=draw(st.booleans()), use_indirect=True, use_color=draw(st.booleans()),
        bounces=draw(st.integers(1, 3)), surfel_budget=draw(st.integers(50, 400)),
        max_solid_angle=draw(st.floats(0.005, 0.2)), light_samples=draw(st.integers(1, 8)),
        world_samples=draw(st.integers(1, 16)), traversal=draw(st.sampled_from(
            ["stack", "chunked_local"])), reorder=draw(st.sampled_from(["none", "morton",
                                                                        "kdtree"])))
    return scene, receivers, options


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=scenes())
def test_random_scenes_bake_finite_non_negative(runtime, case):
    scene, receivers, options = case
    if not np.any(scene.triangle_area() > 0):  # only degenerate triangles: a clear refusal
        with pytest.raises(PbgiError, match="Nothing to bake"):
            bake(scene, receivers, options, runtime=runtime)
        return
    result = bake(scene, receivers, options, runtime=runtime)
    assert result.rgb.shape == (receivers.count, 3)
    assert np.all(np.isfinite(result.rgb)) and np.all(result.rgb >= 0)
