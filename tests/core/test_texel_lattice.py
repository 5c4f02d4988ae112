"""The gather on a texel lattice (texel_lattice.py): where it interpolates, where it refines."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.texel_lattice import (
    MAX_STEP,
    TexelLattice,
    gather_on_lattice,
    lattice_step,
    texel_spacing,
)


def _plane(size: int, spacing: float = 0.01, island=None):
    """Every texel of a size^2 image on the plane z = 0 (texel (x, y) at (x, y) * spacing),
    normal +z; `island(x, y)` -> bool keeps a subset."""
    y, x = np.divmod(np.arange(size * size), size)
    keep = np.ones(x.size, bool) if island is None else island(x, y)
    x, y = x[keep], y[keep]
    lattice = TexelLattice.of_images([(y * size + x, size)])
    position = np.stack([x * spacing, y * spacing, np.zeros(x.size)], 1)
    normal = np.tile([0.0, 0.0, 1.0], (x.size, 1))
    return lattice, position, normal


def _counted(field):
    """A gather of `field(rows)` that counts the rows it was asked for."""
    asked = []

    def gather(rows):
        asked.append(rows.copy())
        return field(rows)

    return gather, asked


def test_lattice_from_flat_texels_and_its_checks():
    lattice = TexelLattice.of_images([(np.array([0, 5, 11]), 4), (np.array([3]), 2)])
    assert lattice.image.tolist() == [0, 0, 0, 1]
    assert lattice.x.tolist() == [0, 1, 3, 1] and lattice.y.tolist() == [0, 1, 2, 1]
    with pytest.raises(ValueError, match="outside its image"):
        TexelLattice(np.zeros(1), np.array([4]), np.zeros(1), np.array([4]))
    with pytest.raises(ValueError, match="outside sizes"):
        TexelLattice(np.ones(1), np.zeros(1), np.zeros(1), np.array([4]))


def test_a_smooth_field_is_gathered_on_the_coarse_lattice_and_interpolated_exactly():
    """A linear field on one island: inside, only the step-8 lattice is gathered (the last
    rows and columns, whose blocks leave the image, refine), each texel once, and the
    bilinear blend reproduces the field."""
    lattice, position, normal = _plane(64)
    field = 1.0 + position[:, :1] + 0.5 * position[:, 1:2]
    values = np.repeat(field, 3, axis=1)
    gather, asked = _counted(lambda rows: values[rows])
    result = gather_on_lattice(lattice, position, normal, gather, step=8)
    rows = np.concatenate(asked)
    assert rows.size == np.unique(rows).size  # no texel gathered twice
    assert result.gathered.sum() == rows.size
    inside = (lattice.x < 48) & (lattice.y < 48)
    on_lattice = (lattice.x % 8 == 0) & (lattice.y % 8 == 0)
    np.testing.assert_array_equal(result.gathered[inside], on_lattice[inside])
    np.testing.assert_allclose(result.value, values, rtol=1e-6)


def test_a_jump_refines_down_to_every_texel_beside_it():
    """A step in the light (a contact shadow's edge at x = 37.5 texels): the blocks across it
    refine to step 1, so every value is exact, and the far side interpolates."""
    lattice, position, normal = _plane(64)
    values = np.where(lattice.x[:, None] >= 38, 0.2, 1.0) * np.ones((1, 3))
    result = gather_on_lattice(lattice, position, normal, lambda rows: values[rows], step=8)
    np.testing.assert_allclose(result.value, values, rtol=1e-6)
    assert result.gathered[(lattice.x == 37) | (lattice.x == 38)].all()
    assert result.gathered.mean() < 0.3


def test_islands_side_by_side_in_the_image_never_mix():
    """Two islands two texels apart in the image but far apart in the world, each lit
    evenly but differently: every texel keeps its own island's light."""
    size = 64
    lattice, position, normal = _plane(size, island=lambda x, y: (x < 30) | (x >= 32))
    position[lattice.x >= 32, 2] = 5.0  # the right island floats 5 m up
    right = lattice.x >= 32
    values = np.where(right[:, None], 0.3, 0.9) * np.ones((1, 3))
    result = gather_on_lattice(lattice, position, normal, lambda rows: values[rows], step=8)
    np.testing.assert_allclose(result.value, values, rtol=1e-6)
    # and with the islands touching in the image (no gap), the world gap still separates them
    lattice, position, normal = _plane(size)
    far = lattice.x >= 30
    position[far, 2] = 5.0
    values = np.where(far[:, None], 0.3, 0.9) * np.ones((1, 3))
    result = gather_on_lattice(lattice, position, normal, lambda rows: values[rows], step=8)
    np.testing.assert_allclose(result.value, values, rtol=1e-6)


def test_a_crease_refines_even_where_the_light_agrees():
    """A fold along x = 20 (the normals 90 degrees apart) under light that happens to agree
    at the corners, but not in between: the texels beside the fold are gathered."""
    lattice, position, normal = _plane(64)
    fold = lattice.x >= 20
    normal[fold] = [1.0, 0.0, 0.0]
    values = np.ones((lattice.count, 3))
    values[(lattice.x >= 17) & (lattice.x <= 22)] = 0.5  # darker along the fold only
    values[lattice.x % 8 == 0] = 1.0
    result = gather_on_lattice(lattice, position, normal, lambda rows: values[rows], step=8)
    beside = (lattice.x >= 17) & (lattice.x <= 22)
    np.testing.assert_allclose(result.value[beside], values[beside], rtol=1e-6)


def test_dark_corners_agree_to_the_image_level_not_their_own():
    """Below FLOOR_FRACTION of the image's mean, corners within the tolerance of that level
    interpolate: a faint gradient in a dark corner is not gathered texel by texel."""
    lattice, position, normal = _plane(64)
    faint = 0.01 + 0.0002 * ((lattice.x + lattice.y) % 3)  # bends 6% of its own level
    values = np.where(lattice.x[:, None] < 32, 1.0, faint[:, None])
    values = values * np.ones((1, 3))
    result = gather_on_lattice(lattice, position, normal, lambda rows: values[rows], step=8)
    dark = (lattice.x >= 32) & (lattice.x < 48) & (lattice.y < 48)  # blocks inside the image
    assert result.gathered[dark].mean() < 0.1
    assert np.abs(result.value - values).max() < 0.01


def test_step_one_gathers_every_texel_and_nothing_twice():
    lattice, position, normal = _plane(16)
    values = np.random.default_rng(1).random((lattice.count, 3))
    gather, asked = _counted(lambda rows: values[rows])
    result = gather_on_lattice(lattice, position, normal, gather, step=1)
    assert result.gathered.all() and np.concatenate(asked).size == lattice.count
    np.testing.assert_array_equal(result.value, values.astype(np.float32))


@pytest.mark.parametrize(("radius", "expected"), [(0.005, 1), (0.02, 2), (0.05, 4),
                                                  (0.079, 4), (0.08, 8), (10.0, MAX_STEP)])
def test_the_first_step_spans_at_most_a_surfel_radius(radius, expected):
    lattice, position, normal = _plane(32, spacing=0.01)
    np.testing.assert_allclose(texel_spacing(lattice, position), [0.01])
    assert lattice_step(lattice, position, radius) == expected
