"""Where a vertex receiver's direct light is traced (receivers.py DIRECT_INSET_RADII)."""

from __future__ import annotations

import numpy as np

from addon.core.bake import bake
from addon.core.receivers import vertex_receivers
from addon.core.scene import LIGHT_SUN, make_light
from addon.core.settings import BakeSettings
from geometry import make_scene, outward_box, quad


def top_face_receivers(lo, hi, z):
    """The top face [lo, hi]^2 at height z as one quad: its four corners' receivers."""
    vertices = np.array([[lo, lo, z], [hi, lo, z], [hi, hi, z], [lo, hi, z]], np.float32)
    corner_vertex = np.arange(4)
    up = np.tile([0.0, 0.0, 1.0], (4, 1))
    center = np.tile([(lo + hi) / 2, (lo + hi) / 2, z], (4, 1))
    return vertex_receivers(vertices, corner_vertex, up, np.full((4, 3), 0.5),
                            corner_face_center=center, corner_face_normal=up)


def test_a_box_top_corner_beside_a_taller_box_is_lit_at_its_vertex(runtime):
    """Box A's top corner at (0, 0, 0.1) lies 1 mm outside a taller box B that overlaps A.
    Cycles traces the corner's light at the vertex: under a sun straight overhead it is lit.
    The gather's inset (a tenth of the way toward the face's center) lies inside B, in the
    dark; the direct light is traced near the vertex instead."""
    sun = make_light(LIGHT_SUN, direction=(0, 0, -1), power=3.0)
    scene = make_scene([(quad((0.1, 0.1, 0), (1, 0, 0), (0, 1, 0), 8), (0.5,) * 3, (0,) * 3),
                        (outward_box((0, 0, 0), (0.2, 0.2, 0.1), 2), (0.5,) * 3, (0,) * 3),
                        (outward_box((0.001, 0.001, 0), (0.05, 0.05, 0.12), 2), (0.5,) * 3,
                         (0,) * 3)], lights=sun)
    vr = top_face_receivers(0.0, 0.2, 0.1)
    settings = BakeSettings(use_direct=True, use_indirect=False, use_color=False)
    value = bake(scene, vr.receivers, settings, runtime=runtime,
                 corners=vr.corners).corner_rgb[:, 0]
    np.testing.assert_allclose(value, 3.0 / np.pi, rtol=1e-4)
