"""Where a vertex receiver's direct light is traced (receivers.py DIRECT_INSET_RADII)."""

from __future__ import annotations

import numpy as np

from addon.core.bake import bake
from addon.core.receivers import vertex_receivers
from addon.core.scene import LIGHT_SUN, make_light
from addon.core.settings import BakeSettings
from geometry import make_scene, outward_box, quad


def top_face_receivers(lo, hi, z, smooth: bool = False):
    """The top face [lo, hi]^2 at height z as one quad: its four corners' receivers; `smooth`:
    with a smooth-shaded box's corner normals (leaning out over the edges)."""
    vertices = np.array([[lo, lo, z], [hi, lo, z], [hi, hi, z], [lo, hi, z]], np.float32)
    corner_vertex = np.arange(4)
    up = np.tile([0.0, 0.0, 1.0], (4, 1))
    center = np.tile([(lo + hi) / 2, (lo + hi) / 2, z], (4, 1))
    normal = up
    if smooth:
        out = np.sign(vertices[:, :2] - center[:, :2])
        normal = np.column_stack([out, np.ones(4)]) / np.sqrt(3.0)
    return vertex_receivers(vertices, corner_vertex, normal, np.full((4, 3), 0.5),
                            corner_face_center=center, corner_face_normal=up)


def overlapping_boxes_scene():
    """A floor, box A [0, 0.2]^2 x [0, 0.1] and a taller box B overlapping A whose side passes
    1 mm from A's top corner at (0, 0, 0.1), under a sun straight overhead."""
    sun = make_light(LIGHT_SUN, direction=(0, 0, -1), power=3.0)
    return make_scene([(quad((0.1, 0.1, 0), (1, 0, 0), (0, 1, 0), 8), (0.5,) * 3, (0,) * 3),
                       (outward_box((0, 0, 0), (0.2, 0.2, 0.1), 2), (0.5,) * 3, (0,) * 3),
                       (outward_box((0.001, 0.001, 0), (0.05, 0.05, 0.12), 2), (0.5,) * 3,
                        (0,) * 3)], lights=sun)


def test_a_smooth_box_top_corner_beside_a_taller_box_is_lit_at_its_vertex(runtime):
    """The same corner smooth-shaded: its shading normal leans out over both edges, so its
    direct light is the mean of the vertex's and the gather's inset's (the face's own edge
    shadows a lamp behind it there) unless that point lies inside another object, as here
    inside B: then the vertex's alone."""
    vr = top_face_receivers(0.0, 0.2, 0.1, smooth=True)
    assert np.all(vr.receivers.geometric_normal[:, 2] > 0.999)  # split off: the top's normal
    settings = BakeSettings(use_direct=True, use_indirect=False, use_color=False)
    value = bake(overlapping_boxes_scene(), vr.receivers, settings, runtime=runtime,
                 corners=vr.corners).corner_rgb[:, 0]
    np.testing.assert_allclose(value, 3.0 / np.pi / np.sqrt(3.0), rtol=1e-4)


def test_a_box_top_corner_beside_a_taller_box_is_lit_at_its_vertex(runtime):
    """Box A's top corner at (0, 0, 0.1) lies 1 mm outside a taller box B that overlaps A.
    Cycles traces the corner's light at the vertex: under a sun straight overhead it is lit.
    The gather's inset (a tenth of the way toward the face's center) lies inside B, in the
    dark; the direct light is traced near the vertex instead."""
    scene = overlapping_boxes_scene()
    vr = top_face_receivers(0.0, 0.2, 0.1)
    settings = BakeSettings(use_direct=True, use_indirect=False, use_color=False)
    value = bake(scene, vr.receivers, settings, runtime=runtime,
                 corners=vr.corners).corner_rgb[:, 0]
    np.testing.assert_allclose(value, 3.0 / np.pi, rtol=1e-4)


def test_a_smooth_box_side_corner_under_a_lamp_behind_its_face_gets_the_mean_of_both_limits(
        runtime):
    """The top corners of a smooth box's side face (x = 0.2) lean out over the top edge. A sun
    from behind that face (-x) but in front of the leaning normal shines over the edge at the
    vertex and is shadowed by the box itself just inside the face: the vertex is where the two
    limits meet (Cycles gives either, as its float rounding goes), so it gets their mean. The
    bottom corners, shading normal the face's (+x), get nothing."""
    light_from = np.array([-0.5, 0.0, 1.0]) / np.sqrt(1.25)
    sun = make_light(LIGHT_SUN, direction=-light_from, power=3.0)
    scene = make_scene([(outward_box((0, 0, 0), (0.2, 0.2, 0.1), 4), (0.5,) * 3, (0,) * 3)],
                       lights=sun)
    vertices = np.array([[0.2, 0.05, 0.05], [0.2, 0.15, 0.05], [0.2, 0.15, 0.1],
                         [0.2, 0.05, 0.1]], np.float32)
    side = np.tile([1.0, 0.0, 0.0], (4, 1))
    normal = side.copy()
    normal[2:] = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    vr = vertex_receivers(vertices, np.arange(4), normal, np.full((4, 3), 0.5),
                          corner_face_center=np.tile([0.2, 0.1, 0.075], (4, 1)),
                          corner_face_normal=side)
    settings = BakeSettings(use_direct=True, use_indirect=False, use_color=False)
    value = bake(scene, vr.receivers, settings, runtime=runtime,
                 corners=vr.corners).corner_rgb[:, 0]
    lit_at_vertex = 3.0 / np.pi * float(normal[2] @ light_from)
    np.testing.assert_allclose(value[2:], 0.5 * lit_at_vertex, rtol=1e-3)
    np.testing.assert_allclose(value[:2], 0.0, atol=1e-6)
