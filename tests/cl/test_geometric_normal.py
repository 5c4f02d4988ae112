"""The gather's geometric-normal hemisphere (Cycles drops diffuse light from below the face's
own plane): kernel against the numpy twin with tilted geometric normals, and a closed form."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.cluster_tree import build_cluster_tree
from addon.core.gather import Gatherer
from addon.core.gather_reference import gather_reference
from addon.core.raster_cube import pixel_directions, pixel_weights
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels
from geometry import inward_box, make_scene


@pytest.mark.parametrize("traversal", ["stack", "chunked_local", "chunked_constant"])
def test_geometric_mask_matches_numpy_twin(runtime, traversal):
    """Random soup, random shading normals, geometric normals tilted 20-80 degrees away from
    them: every traversal equals the twin."""
    rng = np.random.default_rng(11)
    scene = make_scene([(rng.uniform(-1, 1, (40, 3, 3)), (0.5,) * 3, (0, 0, 0))])
    surfels = make_surfels(scene, BakeSettings(surfel_budget=300))
    tree = build_cluster_tree(surfels)
    radiance = rng.uniform(0, 2, (surfels.count, 3)).astype(np.float32)
    pos = rng.uniform(-1.2, 1.2, (8, 3))
    nrm = rng.normal(size=(8, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    side = np.cross(nrm, rng.normal(size=(8, 3)))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    tilt = np.radians(rng.uniform(20, 80, 8))[:, None]
    geo = np.cos(tilt) * nrm + np.sin(tilt) * side
    got = Gatherer(runtime, tree, traversal=traversal).gather(pos, nrm, radiance,
                                                              geometric_normal=geo)
    want = gather_reference(tree, pos, nrm, radiance, geometric_normal=geo)
    plain = gather_reference(tree, pos, nrm, radiance)
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=2e-4 * max(1.0, want.max()))
    assert np.all(want <= plain + 1e-9) and np.any(want < 0.99 * plain)


def test_geometric_normal_at_right_angles_sees_half(runtime):
    """Inside a closed box of uniform radiance 1, a receiver whose geometric normal is at 90
    degrees to its shading normal receives light from a quarter sphere: E / pi = 1/2 (the
    pixel-center mask makes it exact to the raster's resolution, 2%)."""
    scene = make_scene([(inward_box(1.0, 6), (0.0,) * 3, (1, 1, 1))])
    surfels = make_surfels(scene, BakeSettings(surfel_budget=20000))
    tree = build_cluster_tree(surfels)
    pos = np.zeros((3, 3))
    nrm = np.array([[0, 0, 1.0], [0, 1.0, 0], [1.0, 0, 0]])
    geo = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
    g = Gatherer(runtime, tree)
    full = g.gather(pos, nrm, surfels.emission)
    half = g.gather(pos, nrm, surfels.emission, geometric_normal=geo)
    np.testing.assert_allclose(full, 1.0, rtol=0.02)
    np.testing.assert_allclose(half, 0.5, rtol=0.02)


def test_pixel_directions_are_the_pixel_centers():
    """Unit vectors, all in the upper hemisphere, and their cosine-weighted sum is the
    irradiance vector of a uniform sky: (0, 0, pi * 2/3) to the raster's accuracy."""
    d = pixel_directions(8)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-12)
    assert np.all(d[:, 2] > 0)
    vec = (d * pixel_weights(8)[:, None]).sum(axis=0)
    np.testing.assert_allclose(vec[:2], 0.0, atol=1e-9)
    assert abs(vec[2] / (np.pi * 2 / 3) - 1) < 0.02
