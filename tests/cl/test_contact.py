"""Vertex receivers split at contact (addon/core/contact.py): a leg standing with its corner on
a floor grid's vertex splits that vertex's receiver, the corner under the leg bakes dark and the
others lit, as Cycles gives them; a leg beside the vertices splits nothing."""

from __future__ import annotations

import numpy as np

from addon.core.bake import bake
from addon.core.contact import split_at_contact
from addon.core.direct import back_face_fraction
from addon.core.direct_reference import back_face_fraction_reference
from addon.core.receivers import ReceiverCorners, vertex_receivers
from addon.core.settings import BakeSettings
from geometry import make_scene, outward_box, quad

CELLS = 8  # the floor: [-1, 1]^2 at z = 0 in 8 x 8 quads of 0.25


def floor_grid() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The floor as a mesh: vertex positions (V, 3), each corner's vertex (C,) and its face's
    center (C, 3), four corners per quad."""
    g = np.linspace(-1, 1, CELLS + 1)
    x, y = np.meshgrid(g, g, indexing="ij")
    vertices = np.column_stack([x.reshape(-1), y.reshape(-1), np.zeros(x.size)])
    corner_vertex, face_center = [], []
    for i in range(CELLS):
        for j in range(CELLS):
            quad_vertices = [i * (CELLS + 1) + j, (i + 1) * (CELLS + 1) + j,
                             (i + 1) * (CELLS + 1) + j + 1, i * (CELLS + 1) + j + 1]
            center = vertices[quad_vertices].mean(axis=0)
            corner_vertex += quad_vertices
            face_center += [center] * 4
    return vertices, np.array(corner_vertex), np.array(face_center)


def floor_receivers():
    vertices, corner_vertex, face_center = floor_grid()
    up = np.tile([0.0, 0.0, 1.0], (corner_vertex.size, 1))
    vr = vertex_receivers(vertices.astype(np.float32), corner_vertex, up, np.full(up.shape, 0.5),
                          corner_face_center=face_center, corner_face_normal=up)
    return vertices, corner_vertex, face_center, vr


def leg_scene(corner_xy):
    """The floor and a closed 0.1 x 0.1 x 0.5 leg with its low corner at `corner_xy`."""
    lo = (corner_xy[0], corner_xy[1], 0.0)
    hi = (corner_xy[0] + 0.1, corner_xy[1] + 0.1, 0.5)
    return make_scene([(quad((0, 0, 0), (1, 0, 0), (0, 1, 0), CELLS), (0.5,) * 3, (0,) * 3),
                       (outward_box(lo, hi, 2), (0.5,) * 3, (0,) * 3)])


def _vertex_at(vertices, xy) -> int:
    return int(np.argmin(np.linalg.norm(vertices[:, :2] - np.asarray(xy), axis=1)))


def test_contact_rays_match_the_twin(runtime):
    """`near` and `far` in the kernel as in its numpy twin, on random points around a leg."""
    scene = leg_scene((0.0, 0.0))
    rng = np.random.default_rng(5)
    p = rng.uniform([-0.1, -0.1, 0.001], [0.2, 0.2, 0.1], (200, 3)).astype(np.float32)
    n = np.tile(np.float32([0, 0, 1]), (200, 1))
    for near, far in [(0.02, 1e30), (0.05, 0.05), (0.0, 0.3)]:
        got = back_face_fraction(runtime, scene, p, n, samples=8, near=near, far=far)
        want = back_face_fraction_reference(scene, p, n, samples=8, near=near, far=far)
        np.testing.assert_array_equal(got, want, err_msg=f"near {near}, far {far}")
    plain = back_face_fraction(runtime, scene, p, n, samples=8)
    near_too = back_face_fraction(runtime, scene, p, n, samples=8, near=0.02)
    assert np.all(near_too >= plain) and np.any(near_too > plain)


def test_a_leg_on_a_vertex_splits_it_and_bakes_each_corner(runtime):
    vertices, corner_vertex, face_center, vr = floor_receivers()
    scene = leg_scene((0.0, 0.0))
    split = split_at_contact(runtime, scene, vr.receivers, vr.corners, max_step=0.001,
                             reach=0.002)
    at_leg = _vertex_at(vertices, (0, 0))
    receiver = vr.corner_receiver[corner_vertex == at_leg]
    assert np.all(receiver == receiver[0])
    # Four corners, four receivers: the one under the leg, and one per open quad (each
    # borders other surroundings).
    np.testing.assert_array_equal(split.split, [receiver[0]] * 3)
    assert split.receivers.count == vr.receivers.count + 3
    corners = np.flatnonzero(corner_vertex == at_leg)
    assert np.unique(split.corner_receiver[corners]).size == 4
    under = corners[np.all(face_center[corners, :2] > 0, axis=1)]  # the quad under the leg
    assert under.size == 1
    others = np.setdiff1d(corners, under)
    elsewhere = corner_vertex != at_leg
    np.testing.assert_array_equal(split.corner_receiver[elsewhere],
                                  vr.corner_receiver[elsewhere])
    # Each new receiver leans toward its own face: under the leg, or away from it.
    for corner in corners:
        lean = split.receivers.inset[split.corner_receiver[corner], :2]
        np.testing.assert_array_equal(np.sign(lean), np.sign(face_center[corner, :2]))

    settings = BakeSettings(bake_type="ao", ao_distance=0.3, surfel_budget=20000)
    result = bake(scene, vr.receivers, settings, runtime=runtime, corners=vr.corners)
    assert result.rgb.shape == (vr.receivers.count, 3)
    assert result.corner_rgb.shape == (corner_vertex.size, 3)
    assert result.stats["contact_splits"] == 3
    value = result.corner_rgb[:, 0]
    assert value[under[0]] < 0.05, value[corners]
    assert np.all(value[others] > 0.5), value[corners]
    # Without the corners the vertex has one value for all four: the corner under the leg
    # reads lit.
    merged = bake(scene, vr.receivers, settings, runtime=runtime)
    assert merged.corner_rgb is None
    assert float(merged.rgb[receiver[0], 0]) > 0.5


def test_a_leg_beside_the_vertices_splits_nothing(runtime):
    """Cycles bakes a corner at its vertex: a leg 3 cm from the nearest vertex covers none of
    them, and the corners around it keep their shared receivers."""
    vertices, corner_vertex, face_center, vr = floor_receivers()
    scene = leg_scene((0.03, 0.03))
    split = split_at_contact(runtime, scene, vr.receivers, vr.corners, max_step=0.001,
                             reach=0.002)
    assert split.split.size == 0
    np.testing.assert_array_equal(split.corner_receiver, vr.corner_receiver)
    assert split.receivers is vr.receivers


def test_corners_concatenate_with_receiver_offsets():
    _, corner_vertex, _, vr = floor_receivers()
    both = ReceiverCorners.concatenate([vr.corners, vr.corners],
                                       [vr.receivers.count, vr.receivers.count])
    assert both.count == 2 * corner_vertex.size
    np.testing.assert_array_equal(both.corner_receiver[corner_vertex.size:],
                                  vr.corner_receiver + vr.receivers.count)
    np.testing.assert_array_equal(both.corner_inset[:corner_vertex.size], vr.corners.corner_inset)
