"""The image bake's gather on a texel lattice (bake.py with texel_lattice.py), end to end: a
floor baked into an image around a box standing on it, under a sun, on the lattice and at
every texel."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from addon.core.bake import bake
from addon.core.scene import LIGHT_SUN, make_light
from addon.core.settings import BakeSettings
from addon.core.texel_lattice import TexelLattice
from addon.core.texels import rasterize_uv, texel_receivers
from geometry import make_scene, outward_box, quad

SIZE = 256


def floor_image():
    """A 2 x 2 m floor (its own UVs: x, y over the floor) around a box 0.4 m high, a sun from
    the side; the floor's texels as receivers, and their lattice."""
    sun = make_light(LIGHT_SUN, direction=(0.4, 0.3, -1.0), power=3.0)
    floor = quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 12)
    scene = make_scene([(floor, (0.5,) * 3, (0,) * 3),
                        (outward_box((-0.25, -0.2, 0), (0.15, 0.2, 0.4), 4), (0.7, 0.3, 0.2),
                         (0,) * 3)], lights=sun)
    uv = (floor[:, :, :2] + 1.0) / 2.0
    coverage = rasterize_uv(uv, SIZE)
    receivers = texel_receivers(coverage, floor, np.tile([0.0, 0.0, 1.0], (len(floor), 3, 1)))
    return scene, receivers, TexelLattice.of_images([(coverage.texel, SIZE)])


@pytest.mark.parametrize("kind", ["diffuse", "ao"])
def test_the_lattice_gathers_a_fraction_of_the_texels_and_matches_every_texel(runtime, kind):
    """Texels 8 mm apart, surfels 6 cm wide: the gather starts 4 texels apart, refines along
    the box's foot (the floor under it is closed: gathered texel by texel) and where the
    light bounced off it bends (measured: 53% of the texels gathered for the light, 18% for
    AO), and every texel is within 2% of the brightest of what the every-texel bake gives
    (99.5% within 1%)."""
    scene, receivers, lattice = floor_image()
    settings = (BakeSettings(use_direct=False, use_color=False, surfel_budget=1500)
                if kind == "diffuse" else
                BakeSettings(bake_type="ao", ao_distance=1.0, surfel_budget=1500))
    on_lattice = bake(scene, receivers, settings, runtime=runtime, lattice=lattice)
    every = bake(scene, receivers, replace(settings, adaptive_texels=False), runtime=runtime,
                 lattice=lattice)
    assert "lattice_step" not in every.stats
    assert on_lattice.stats["lattice_step"] >= 4
    assert on_lattice.stats["lattice_gathered"] < (0.6 if kind == "diffuse" else 0.3) * \
        receivers.count
    scale = float(every.rgb.max())
    error = np.abs(on_lattice.rgb - every.rgb).max(axis=1) / scale
    worst = np.argsort(-error)[:5]
    where = [(int(lattice.x[i]), int(lattice.y[i]), float(error[i])) for i in worst]
    assert error.max() <= 0.02, f"worst texels (x, y, error): {where}"
    assert np.quantile(error, 0.995) <= 0.01, f"worst texels (x, y, error): {where}"


def test_the_lattice_is_refused_with_corners_and_must_match_the_receivers(runtime):
    scene, receivers, lattice = floor_image()
    half = TexelLattice(lattice.image[:10], lattice.x[:10], lattice.y[:10], lattice.sizes)
    with pytest.raises(ValueError, match="texels for"):
        bake(scene, receivers, BakeSettings(), runtime=runtime, lattice=half)
