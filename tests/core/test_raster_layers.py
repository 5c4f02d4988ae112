"""The raster cube's layer rules, one pixel at a time (the numpy twin `RasterCube.add`, which
the kernel matches on random scenes in tests/cl/test_gather.py): which fragment joins the
front layer, which goes behind it and which is hidden."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.gather_reference import RasterCube

LIT, BLACK = np.ones(3), np.zeros(3)


@pytest.fixture
def cube() -> RasterCube:
    return RasterCube(8)


def layers(rc: RasterCube, p: int = 0) -> tuple[float, float, float, float]:
    """(front coverage, front red, back coverage, back red) of pixel p."""
    return (float(rc.front_cov[p]), float(rc.front_rgb[p, 0]), float(rc.back_cov[p]),
            float(rc.back_rgb[p, 0]))


def test_pieces_of_one_surface_add_up_in_the_front_layer(cube):
    cube.add(0, 0.5, LIT, 2.0, 0.1)
    cube.add(0, 0.5, 2 * LIT, 2.05, 0.1)
    assert layers(cube) == pytest.approx((1.0, 1.5, 0.0, 0.0))


def test_a_back_face_behind_a_facing_surface_is_hidden(cube):
    """The far side of a slab (black, facing away) in the depth range of the slab's near
    side, or beyond it: it adds neither coverage nor light, so what the pixel shows past the
    slab's edge (the back layer) keeps its share."""
    cube.add(0, 0.6, LIT, 1.0, 0.02)                   # the slab's bottom, facing the receiver
    cube.add(0, 0.6, BLACK, 1.05, 0.02, facing=False)  # its top, within the front's range
    cube.add(0, 0.6, BLACK, 1.5, 0.02, facing=False)   # a back face farther behind
    cube.add(0, 0.4, 2 * LIT, 3.0, 0.1)                # the lit ceiling past the slab's edge
    assert layers(cube) == pytest.approx((0.6, 0.6, 0.4, 0.8))
    composited = cube.pixel_values(np.ones(cube.npix))[0, 0]
    assert composited == pytest.approx(0.6 + 0.8)


def test_a_back_face_in_front_of_the_front_layer_takes_its_place(cube):
    """A receiver inside another box (a contact): the box's back faces are the nearest thing
    and hide what lies beyond them."""
    cube.add(0, 1.0, LIT, 3.0, 0.1)
    cube.add(0, 1.0, BLACK, 0.2, 0.01, facing=False)
    assert layers(cube) == pytest.approx((1.0, 0.0, 1.0, 1.0))
    assert not cube.front_facing[0]
    assert cube.pixel_values(np.ones(cube.npix))[0, 0] == pytest.approx(0.0)


def test_back_faces_add_up_until_a_facing_surface_joins(cube, monkeypatch):
    """Back faces drawn before the face in front of them: the facing pieces that join the
    layer hide its black up to their own coverage (BLACK_HIDDEN), as they hide back faces
    drawn after them; without the rule the black kept covering (a box's underside seen from
    above, drawn before its top, blocked the floor's share: -1.7% in a furnace)."""
    import addon.core.gather_reference as twin

    cube.add(0, 0.5, BLACK, 1.0, 0.05, facing=False)
    cube.add(0, 0.5, BLACK, 1.02, 0.05, facing=False)  # no facing surface yet: they add up
    assert layers(cube) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    cube.add(0, 0.2, LIT, 1.01, 0.05)                  # a facing piece joins the layer ...
    assert layers(cube) == pytest.approx((1.0, 0.2, 0.0, 0.0))  # ... and hides 0.2 of black
    cube.add(0, 0.3, BLACK, 1.03, 0.05, facing=False)  # later back faces are hidden
    assert layers(cube) == pytest.approx((1.0, 0.2, 0.0, 0.0))
    cube.add(0, 0.9, LIT, 1.0, 0.05)                   # hides the 0.8 of black left
    assert layers(cube) == pytest.approx((1.1, 1.1, 0.0, 0.0))
    monkeypatch.setattr(twin, "BLACK_HIDDEN", 0)
    old = twin.RasterCube(cube.res)
    old.add(0, 1.0, BLACK, 1.0, 0.05, facing=False)
    old.add(0, 0.2, LIT, 1.01, 0.05)
    assert layers(old) == pytest.approx((1.2, 0.2, 0.0, 0.0))


@pytest.mark.parametrize("joins", [0, 1])
def test_pieces_of_one_plane_past_the_front_range(cube, monkeypatch, joins):
    """A floor seen at a grazing angle: its far piece lies well past the front layer's depth
    range but on its plane. With PLANE_JOINS (gather_rules.py; off by default) it adds to the
    front and its light counts; without, it goes behind, where the full front leaves it
    nothing. A piece of another surface at that depth goes behind either way."""
    import addon.core.gather_reference as twin

    monkeypatch.setattr(twin, "PLANE_JOINS", joins)
    floor = np.array([0.0, 0.0, 1.0, 1.0])
    wall = np.array([1.0, 0.0, 0.0, 3.0])
    cube.add(0, 0.6, LIT, 2.0, 0.1, plane=floor)
    cube.add(0, 0.5, 2 * LIT, 3.0, 0.1, plane=floor)
    cube.add(0, 0.3, 4 * LIT, 4.0, 0.1, plane=wall)
    if joins:
        assert layers(cube) == pytest.approx((1.1, 1.6, 0.3, 1.2))
        assert cube.front_plane_cov[0] == pytest.approx(1.1)
        assert cube.pixel_values(np.ones(cube.npix))[0, 0] == pytest.approx(1.6)
    else:
        assert layers(cube) == pytest.approx((0.6, 0.6, 0.8, 2.2))
        assert cube.pixel_values(np.ones(cube.npix))[0, 0] == pytest.approx(0.6 + 0.4 * 2.2 / 0.8)
