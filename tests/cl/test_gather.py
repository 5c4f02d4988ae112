"""The gather kernel against its numpy twin, against closed forms, and the whole bake pipeline.

Closed forms (docs/design.md section 9): completeness (every surfel counted once), point under a
coaxial disk, disk-to-disk form factor, an occluder against a ray-cast reference, the furnace.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.bake import bake
from addon.core.cl_runtime import expand_includes
from addon.core.cluster_tree import build_cluster_tree
from addon.core.errors import BakeCancelled
from addon.core.gather import Gatherer
from addon.core.gather_reference import gather_reference
from addon.core.records import C_STRUCTS
from addon.core.scene import Receivers
from addon.core.settings import BakeSettings
from addon.core.surfels import make_surfels
from geometry import centroid_receivers, disk, inward_box, make_scene, quad, uv_sphere


def _tree(scene, budget):
    surfels = make_surfels(scene, BakeSettings(surfel_budget=budget))
    return surfels, build_cluster_tree(surfels)


def test_record_layouts_match_c_structs(runtime):
    """sizeof/offsetof of the C structs equal the numpy dtypes (one source of truth)."""
    import pyopencl as cl

    fields = [(s, f) for s, dt in C_STRUCTS.items() for f in dt.names]
    body = "\n".join(
        [f"out[{2 * k}] = offsetof({s}, {f});" for k, (s, f) in enumerate(fields)]
        + [f"out[{2 * len(fields) + k}] = sizeof({s});" for k, s in enumerate(C_STRUCTS)])
    src = ('#include "records.h"\n#define offsetof(t, m) ((int)(size_t)&(((t *)0)->m))\n'
           f"__kernel void layout(__global int *out) {{ {body} }}")
    prg = cl.Program(runtime.context, expand_includes(src)).build(
        options=list(runtime.build_options({})))
    out = np.zeros(2 * len(fields) + len(C_STRUCTS), np.int32)
    buf = cl.Buffer(runtime.context, cl.mem_flags.WRITE_ONLY, out.nbytes)
    cl.Kernel(prg, "layout")(runtime.queue, (1,), None, buf)
    cl.enqueue_copy(runtime.queue, out, buf)
    for k, (s, f) in enumerate(fields):
        assert out[2 * k] == C_STRUCTS[s].fields[f][1], (s, f)
    for k, s in enumerate(C_STRUCTS):
        assert out[2 * len(fields) + k] == C_STRUCTS[s].itemsize, s


@pytest.mark.parametrize("res,half,parts,occlusion", [
    (8, False, 1, False), (8, True, 1, False), (4, False, 1, False), (8, False, 6, False),
    (8, False, 1, True), (8, True, 6, True)])
def test_raster_cube_size_matches_python(runtime, res, half, parts, occlusion):
    """sizeof(raster_cube) is what the constant traversal allocates per receiver (and what
    a work-item keeps with the cube in parts)."""
    import pyopencl as cl

    from addon.core.gather_rules import kernel_defines
    from addon.core.raster_cube import raster_cube_bytes

    src = ('#include "raster.h"\n'
           "__kernel void cube_size(__global int *out) { out[0] = sizeof(raster_cube); }")
    prg = cl.Program(runtime.context, expand_includes(src)).build(
        options=list(runtime.build_options({"RES": res, "CUBE_HALF": int(half), "CUBE_PARTS": parts,
                                            "PBGI_OCCLUSION": int(occlusion),
                                            **kernel_defines()})))
    out = np.zeros(1, np.int32)
    buf = cl.Buffer(runtime.context, cl.mem_flags.WRITE_ONLY, out.nbytes)
    cl.Kernel(prg, "cube_size")(runtime.queue, (1,), None, buf)
    cl.enqueue_copy(runtime.queue, out, buf)
    assert out[0] == raster_cube_bytes(res, half, parts, occlusion)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_matches_numpy_twin(runtime, seed):
    """Random triangle soup with random radiances: kernel == numpy reference (float rounding)."""
    rng = np.random.default_rng(seed)
    tris = rng.uniform(-1, 1, (40, 3, 3))
    scene = make_scene([(tris[:20], (0.5, 0.5, 0.5), (0, 0, 0)),
                        (tris[20:], (0.5, 0.5, 0.5), (0, 0, 0))])
    surfels, tree = _tree(scene, 300)
    radiance = rng.uniform(0, 2, (surfels.count, 3)).astype(np.float32)
    pos = rng.uniform(-1.2, 1.2, (6, 3))
    nrm = rng.normal(size=(6, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    res = 8 if seed != 2 else 6
    got = Gatherer(runtime, tree, res=res).gather(pos, nrm, radiance)
    want = gather_reference(tree, pos, nrm, radiance, res=res)
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=2e-4 * max(1.0, want.max()))
    assert np.all(np.isfinite(got)) and np.all(got >= 0)


def test_kernel_matches_numpy_twin_with_plane_joins(runtime, monkeypatch):
    """The PLANE_JOINS rule (gather_rules.py; off by default) in the kernel and the twin: a
    long floor seen at grazing angles from near it, a wall and a box on it. With the rule on,
    kernel == twin, and the result differs from the rule off (the rule is exercised)."""
    import addon.core.gather as gather_module
    import addon.core.gather_reference as twin

    floor = quad((0, 0, 0), (3, 0, 0), (0, 1, 0), 12)
    wall = quad((0, 1, 0.5), (3, 0, 0), (0, 0, 0.5), 6)
    scene = make_scene([(floor, (0.5, 0.5, 0.5), (0, 0, 0)),
                        (np.concatenate([wall, inward_box(0.2, 2)[:, ::-1] + (1, 0, 0.2)]),
                         (0.5, 0.5, 0.5), (0, 0, 0))])
    surfels, tree = _tree(scene, 800)
    rng = np.random.default_rng(3)
    radiance = rng.uniform(0, 2, (surfels.count, 3)).astype(np.float32)
    pos = np.column_stack([rng.uniform(-2.5, 2.5, 8), rng.uniform(-0.8, 0.8, 8),
                           rng.uniform(0.02, 0.2, 8)])
    nrm = np.column_stack([rng.uniform(-0.6, 0.6, (8, 2)), np.ones(8)])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    off = Gatherer(runtime, tree).gather(pos, nrm, radiance)
    defines = gather_module.kernel_defines
    monkeypatch.setattr(gather_module, "kernel_defines",
                        lambda: {**defines(), "PLANE_JOINS": "1"})
    monkeypatch.setattr(twin, "PLANE_JOINS", 1)
    got = Gatherer(runtime, tree).gather(pos, nrm, radiance)
    want = gather_reference(tree, pos, nrm, radiance)
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=2e-4 * max(1.0, want.max()))
    assert np.abs(got - off).max() > 1e-3 * off.max()


def _soup(seed: int, receivers: int):
    """A soup of 40 crossing triangles (2000-surfel budget) with random surfel radiances, and
    `receivers` random points with random unit normals: (tree, radiance, position, normal)."""
    rng = np.random.default_rng(seed)
    scene = make_scene([(rng.uniform(-1, 1, (40, 3, 3)), (0.5, 0.5, 0.5), (0, 0, 0))])
    surfels, tree = _tree(scene, 2000)
    radiance = rng.uniform(0, 2, (surfels.count, 3)).astype(np.float32)
    pos = rng.uniform(-1.2, 1.2, (receivers, 3))
    nrm = rng.normal(size=(receivers, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return tree, radiance, pos, nrm


@pytest.mark.parametrize("traversal", ["stack", "chunked_local", "chunked_constant"])
def test_half_cube_matches_numpy_twin(runtime, traversal):
    """CUBE_HALF (coverage and colors in half floats) stays within half precision's sums of
    the float cube, with every traversal (the constant one keeps the cubes in global memory);
    the float stack traversal against the twin too. (The chunked ones draw in another order,
    which random soups of crossing triangles make matter: test_traversals.py.)"""
    tree, radiance, pos, nrm = _soup(7, 64)
    got = Gatherer(runtime, tree, traversal=traversal, cube_half=True).gather(pos, nrm, radiance)
    want = Gatherer(runtime, tree, traversal=traversal).gather(pos, nrm, radiance)
    np.testing.assert_allclose(got, want, rtol=1e-2, atol=2e-3 * max(1.0, want.max()))
    if traversal == "stack":  # the twin is slow: a few receivers are enough
        np.testing.assert_allclose(got[:8], gather_reference(tree, pos[:8], nrm[:8], radiance),
                                   rtol=1e-2, atol=2e-3 * max(1.0, want.max()))


def _without_open_behind(monkeypatch):
    import addon.core.gather as gather_module

    defines = gather_module.kernel_defines
    monkeypatch.setattr(gather_module, "kernel_defines",
                        lambda: {**defines(), "OPEN_BEHIND": "0"})


@pytest.mark.parametrize("parts,occlusion", [(2, False), (6, False), (24, False), (6, True)])
def test_cube_parts_give_the_whole_cube(runtime, monkeypatch, parts, occlusion):
    """The cube split over `parts` work-items per receiver (raster.h CUBE_PARTS): the parts'
    light (or AO) adds up to the one-cube stack traversal's, every part counts the same nodes
    and splats, and a batch boundary inside the receivers changes nothing. Exactly so without
    OPEN_BEHIND, whose node decisions read one pixel that only one part holds (next test)."""
    _without_open_behind(monkeypatch)
    tree, radiance, pos, nrm = _soup(11, 77)
    whole = Gatherer(runtime, tree, cube_parts=1, counters=True, occlusion=occlusion)
    want = whole.gather(pos, nrm, radiance)
    split = Gatherer(runtime, tree, cube_parts=parts, counters=True, occlusion=occlusion,
                     batch_size=40)
    got = split.gather(pos, nrm, radiance)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6 * max(1.0, want.max()))
    np.testing.assert_array_equal(split.last_counters[:, :5], whole.last_counters[:, :5])
    assert want.max() > 0


@pytest.mark.parametrize("occlusion", [False, True])
def test_cube_parts_with_open_behind_stay_close_to_the_whole_cube(runtime, occlusion):
    """With OPEN_BEHIND (gather_rules.py) a part decides whether to open a node by the front
    layer of the node's pixel only when it holds that pixel, so parts differ a little from the
    whole cube (on the accuracy suite not at all: interior_indirect_b1 4.24% in 6 parts and
    whole); on crossing triangles within 5% per receiver and 1% in all."""
    tree, radiance, pos, nrm = _soup(11, 77)
    want = Gatherer(runtime, tree, cube_parts=1, occlusion=occlusion).gather(pos, nrm, radiance)
    got = Gatherer(runtime, tree, cube_parts=6, occlusion=occlusion).gather(pos, nrm, radiance)
    np.testing.assert_allclose(got, want, rtol=0.05, atol=1e-3 * max(1.0, want.max()))
    np.testing.assert_allclose(got.sum(), want.sum(), rtol=0.01)


def test_auto_cube_parts_by_device_and_size():
    """CPUs draw whole cubes; GPUs split small gathers, most where the card would idle."""
    from addon.core.gather import AUTO_PARTS_ITEMS, auto_cube_parts

    assert auto_cube_parts(False, 8, 100) == 1
    assert auto_cube_parts(True, 8, 1695) == 12
    assert auto_cube_parts(True, 8, 20_000) == 2
    assert auto_cube_parts(True, 8, 5_000) == 6
    assert auto_cube_parts(True, 8, AUTO_PARTS_ITEMS) == 1
    assert auto_cube_parts(True, 6, 1695) == 6  # 3 * 6 = 18 rows' worth: 12 does not divide
    for res in (4, 6, 8, 16):
        for n in (1, 5000, 40_000, 10**6):
            assert (3 * res) % auto_cube_parts(True, res, n) == 0


def test_cube_parts_must_cut_whole_rows(runtime):
    surfels, tree = _tree(make_scene([(np.random.default_rng(0).uniform(-1, 1, (4, 3, 3)),
                                       (0.5, 0.5, 0.5), (0, 0, 0))]), 50)
    with pytest.raises(ValueError, match="cube_parts"):
        Gatherer(runtime, tree, cube_parts=5)
    with pytest.raises(ValueError, match="cube_parts"):
        Gatherer(runtime, tree, cube_parts=2, traversal="chunked_local")


@pytest.mark.parametrize("parts", [1, 6])
def test_completeness_every_surfel_once(runtime, parts):
    """Sum of the areas the traversal reaches (culling off) = total surfel area, everywhere
    (with the cube in parts, once over the parts too)."""
    rng = np.random.default_rng(5)
    scene = make_scene([(rng.uniform(-2, 2, (300, 3, 3)), (0.5,) * 3, (0, 0, 0))])
    surfels, tree = _tree(scene, 5000)
    pos = rng.uniform(-3, 3, (256, 3))
    nrm = rng.normal(size=(256, 3))
    g = Gatherer(runtime, tree, completeness_test=True, cube_parts=parts)
    got = g.gather(pos, nrm, np.ones((surfels.count, 3), np.float32))[:, 0]
    np.testing.assert_allclose(got, surfels.area.sum(dtype=np.float64), rtol=1e-4)


def _coaxial(runtime, rho):
    """E / pi at radius rho under an emitting disk (radius 1, height 1, radiance 1)."""
    scene = make_scene([(disk(1.0, 1.0, facing_up=False), (0.5,) * 3, (1, 1, 1))])
    surfels, tree = _tree(scene, 20000)
    pos = np.column_stack([rho, np.zeros_like(rho), np.zeros_like(rho)])
    nrm = np.tile([0.0, 0.0, 1.0], (len(rho), 1))
    return Gatherer(runtime, tree).gather(pos, nrm, surfels.emission)[:, 0]


def test_point_under_coaxial_disk(runtime):
    """E / pi = 1/2 (1 - (h^2 + rho^2 - a^2) / sqrt((h^2 + rho^2 + a^2)^2 - 4 a^2 rho^2))."""
    rho = np.array([0.0, 0.3, 0.6, 0.9, 1.3])
    exact = 0.5 * (1 - (1 + rho**2 - 1) / np.sqrt((2 + rho**2) ** 2 - 4 * rho**2))
    got = _coaxial(runtime, rho)
    assert abs(got[0] - 0.5) < 0.02 * 0.5  # the number: center within 2% of 0.5
    np.testing.assert_allclose(got, exact, rtol=0.025)


def test_disk_to_disk_form_factor_through_the_bake(runtime):
    """Two coaxial unit disks 1 apart, one emitting 1: the receiver's area-weighted mean of the
    direct pass is the form factor F = (X - sqrt(X^2 - 4)) / 2, X = 3 (0.382); indirect is 0."""
    emitter = disk(1.0, 1.0, facing_up=False)
    receiver = disk(0.0, 1.0, facing_up=True, rings=12, segments=48)
    scene = make_scene([(emitter, (0.8,) * 3, (1, 1, 1)), (receiver, (0.8,) * 3, (0, 0, 0))])
    # Receivers at the receiver disk's triangle centroids, weighted by triangle area.
    area = 0.5 * np.linalg.norm(np.cross(receiver[:, 1] - receiver[:, 0],
                                         receiver[:, 2] - receiver[:, 0]), axis=1)
    rec = Receivers(receiver.mean(axis=1), np.tile([0, 0, 1.0], (len(receiver), 1)),
                    np.full((len(receiver), 3), 0.8))
    settings = BakeSettings(use_direct=True, use_indirect=False, use_color=False,
                            surfel_budget=20000)
    direct = bake(scene, rec, settings, runtime=runtime).rgb[:, 0]
    form_factor = (3 - np.sqrt(5)) / 2
    assert abs(np.average(direct, weights=area) - form_factor) < 0.02 * form_factor
    settings = BakeSettings(use_direct=False, use_indirect=True, use_color=False,
                            surfel_budget=20000)
    indirect = bake(scene, rec, settings, runtime=runtime).rgb[:, 0]
    # Light seen straight from an emitter is direct; the only indirect path bounces off the
    # receiver disk itself and then the emitter's albedo back: small, but not zero.
    assert np.average(indirect, weights=area) < 0.5 * form_factor


def test_occluder_against_ray_casting(runtime):
    """A black square between a point and a big emitter: compare with cosine-weighted rays."""
    emitter = quad((0, 0, 2), (0, 3, 0), (3, 0, 0), 16)  # faces -z
    blocker = quad((0, 0, 1), (0, 0.4, 0), (0.4, 0, 0), 8)  # faces -z
    scene = make_scene([(emitter, (0, 0, 0), (1, 1, 1)), (blocker, (0, 0, 0), (0, 0, 0))])
    surfels, tree = _tree(scene, 20000)
    xs = np.array([0.0, 0.3, 0.6, 1.0])
    pos = np.column_stack([xs, np.zeros(4), np.zeros(4)])
    got = Gatherer(runtime, tree).gather(pos, np.tile([0, 0, 1.0], (4, 1)), surfels.emission)
    rng = np.random.default_rng(1)
    u1, u2 = rng.random(400_000), rng.random(400_000)
    d = np.column_stack([np.sqrt(u1) * np.cos(2 * np.pi * u2), np.sqrt(u1) * np.sin(2 * np.pi * u2),
                         np.sqrt(1 - u1)])
    for x, value in zip(xs, got[:, 0]):
        hit_e = np.all(np.abs(np.column_stack([x + d[:, 0] * 2 / d[:, 2],
                                               d[:, 1] * 2 / d[:, 2]])) <= 3, axis=1)
        hit_b = np.all(np.abs(np.column_stack([x + d[:, 0] / d[:, 2], d[:, 1] / d[:, 2]]))
                       <= 0.4, axis=1)
        expected = np.mean(hit_e & ~hit_b)
        assert abs(value - expected) < 0.03 * expected, (x, value, expected)


@pytest.fixture(scope="module")
def furnace():
    """Closed box, albedo 0.5, uniform emission 1, no lamps."""
    return make_scene([(inward_box(1.0, 6), (0.5,) * 3, (1, 1, 1))])


def test_furnace_direct_and_bounces(runtime, furnace):
    """Direct = L; indirect after n bounces = L (rho + ... + rho^n), within 2%, n = 1..4."""
    rec = centroid_receivers(furnace)
    direct = bake(furnace, rec, BakeSettings(use_direct=True, use_indirect=False, use_color=False,
                                             surfel_budget=30000), runtime=runtime).rgb
    assert abs(direct.mean() - 1.0) < 0.02
    for n in range(1, 5):
        settings = BakeSettings(use_direct=False, use_color=False, bounces=n, surfel_budget=30000)
        got = bake(furnace, rec, settings, runtime=runtime).rgb
        expected = sum(0.5**k for k in range(1, n + 1))
        assert abs(got.mean() - expected) < 0.02 * expected, (n, got.mean(), expected)
        assert got.min() > 0.9 * expected


@pytest.mark.parametrize("bounces", [1, 4, 8])
def test_furnace_within_one_percent_at_one_to_eight_bounces(runtime, furnace, bounces):
    """Issue 10's limit: the closed furnace's indirect light L (rho + ... + rho^n) within 1%
    at 1 to 8 bounces. Each gather lost about 1% of the uniform field before flat clusters'
    solid angles were corrected for their extent (SOLID_ANGLE_CORRECTION: -0.65%, -1.23%,
    -1.54% without it, -0.2% with)."""
    rec = centroid_receivers(furnace)
    settings = BakeSettings(use_direct=False, use_color=False, bounces=bounces,
                            surfel_budget=30000)
    got = bake(furnace, rec, settings, runtime=runtime).rgb
    expected = sum(0.5**k for k in range(1, bounces + 1))
    assert abs(got.mean() / expected - 1.0) < 0.01, (bounces, got.mean(), expected)


def test_color_pass_and_cancel(runtime, furnace):
    rec = centroid_receivers(furnace)
    color = bake(furnace, rec, BakeSettings(use_direct=False, use_indirect=False, use_color=True),
                 runtime=runtime)
    np.testing.assert_allclose(color.rgb, 0.5)
    with pytest.raises(BakeCancelled):
        bake(furnace, rec, BakeSettings(surfel_budget=2000), runtime=runtime,
             cancel=lambda: True)
    stages = []
    bake(furnace, rec, BakeSettings(surfel_budget=2000), runtime=runtime,
         progress=lambda name, frac: stages.append((name, frac)))
    fracs = [f for _, f in stages]
    assert fracs == sorted(fracs) and fracs[-1] == 1.0


def test_auto_device_retries_the_next_device(runtime, furnace, monkeypatch):
    """With device AUTO a failing device (here one that has vanished) is skipped: the bake runs
    on the next and says which failed and why; with every device failing, one clear error."""
    import addon.core.bake as bake_module
    from addon.core.cl_runtime import DeviceInfo
    from addon.core.errors import DeviceError

    gone = DeviceInfo(id="Vanished::GPU", name="Vanished GPU", platform="Vanished",
                      global_mem_bytes=1 << 30, max_alloc_bytes=1 << 28, compute_units=1,
                      is_gpu=True)
    rec = centroid_receivers(furnace)
    settings = BakeSettings(surfel_budget=2000)
    monkeypatch.setattr(bake_module, "list_devices", lambda: [gone, runtime.info])
    result = bake(furnace, rec, settings)
    assert result.stats["device"] == runtime.info.label
    assert len(result.stats["failed_devices"]) == 1
    assert "Vanished GPU" in result.stats["failed_devices"][0]
    monkeypatch.setattr(bake_module, "list_devices", lambda: [gone])
    with pytest.raises(DeviceError, match="Every OpenCL device failed"):
        bake(furnace, rec, settings)


def test_point_near_a_fan_of_slivers(runtime):
    """A 40 m disk triangulated as 24 rings of 96 segments (its center a fan of slivers, each
    smaller than a surfel but longer than one): E / pi under its center at 5 cm to 2 m is
    1 - h^2 / (R^2 + h^2) within 3%. Slivers drawn as disks at their centroids left the fan's
    center empty (2% at 5 cm, before)."""
    scene = make_scene([(disk(0.0, 20.0, facing_up=False, rings=24), (0.5,) * 3, (1, 1, 1))])
    surfels, tree = _tree(scene, 20000)
    h = np.array([0.05, 0.2, 0.5, 1.0])
    pos = np.column_stack([np.full(4, 0.013), np.full(4, 0.007), -h])
    nrm = np.tile([0.0, 0.0, 1.0], (4, 1))
    got = Gatherer(runtime, tree).gather(pos, nrm, surfels.emission)[:, 0]
    np.testing.assert_allclose(got, 1 - h**2 / (400 + h**2), rtol=0.03)



def test_flat_splats_are_foreshortened_rectangles(monkeypatch):
    """RECT_SPLATS (gather_rules.py): a flat splat seen at an angle covers a rectangle of its
    solid angle shaped like its foreshortened footprint, not a square. In a closed box of
    radiance 1 every pixel should show 1; the pixels' cosine-weighted deviations from 1 at three
    receivers (the floor's center, near a floor corner, a point tilted toward a wall; twin, 6000
    surfels) shrink by a quarter in all (0.762 -> 0.569)."""
    import addon.core.gather_reference as twin
    from addon.core.gather_reference import render_cube
    from addon.core.raster_cube import pixel_weights

    surfels, tree = _tree(make_scene([(inward_box(1.0, 8), (0.5,) * 3, (0, 0, 0))]), 6000)
    radiance = np.ones((surfels.count, 3))
    power = tree.node_power(radiance.astype(np.float32)).astype(np.float64)
    receivers = [((0.0, 0.0, -0.999), (0.0, 0.0, 1.0)), ((0.9, 0.9, -0.999), (0.0, 0.0, 1.0)),
                 ((0.3, 0.2, 0.1), (0.6, 0.0, 0.8))]
    weights = pixel_weights(8)

    def deviation() -> float:
        total = 0.0
        for point, normal in receivers:
            rc, _ = render_cube(tree, power, radiance, np.array(point), np.array(normal),
                                offset=1e-4)
            shown = rc.pixel_values(weights).mean(axis=1) / weights
            total += float(np.abs(shown - 1.0) @ weights)
        return total

    rect = deviation()
    monkeypatch.setattr(twin, "RECT_SPLATS", 0)
    square = deviation()
    print(f"pixel deviations: rectangles {rect:.3f}, squares {square:.3f}")
    assert rect < 0.85 * square, (rect, square)


@pytest.mark.parametrize("own_convex", [True, False])
def test_a_point_on_a_convex_sphere_sees_its_whole_hemisphere(runtime, monkeypatch, own_convex):
    """A sphere (radius 0.3) inside a box whose walls emit 1: a point on the sphere sees the
    walls over its whole hemisphere, E / pi = 1 (its own surface lies behind its tangent
    plane). The sphere's surfels are tangent disks 0.09 wide, so a point between their
    centers lies behind its neighbors' disks, by less than the sphere bending away puts it:
    OWN_CONVEX_* skip those disks (off, they covered up to half the view in black: the
    stripes of 0.22 among 0.57 on a torus baked into an image). The kernel and its twin."""
    from addon.core import gather_rules

    if not own_convex:
        monkeypatch.setitem(gather_rules.RULES, "OWN_CONVEX_COS", 2.0)
        monkeypatch.setattr(gather_rules, "OWN_CONVEX_COS", 2.0)
    scene = make_scene([(uv_sphere(0.3), (0.5,) * 3, (0, 0, 0)),
                        (inward_box(2.0, 4), (0.5,) * 3, (1, 1, 1))])
    surfels, tree = _tree(scene, 4000)
    rng = np.random.default_rng(3)
    nrm = rng.normal(size=(64, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    pos = 0.3 * nrm
    got = Gatherer(runtime, tree).gather(pos, nrm, surfels.emission)[:, 0]
    ref = gather_reference(tree, pos[::8], nrm[::8], surfels.emission)[:, 0]
    np.testing.assert_allclose(got[::8], ref, rtol=2e-3, atol=2e-4)
    if own_convex:
        np.testing.assert_allclose(got, 1.0, atol=0.03)
    else:
        assert got.min() < 0.9  # the defect it guards against


def test_a_receiver_on_a_neighbors_disk_does_not_see_it(runtime, monkeypatch):
    """A receiver lying in a facing surfel's plane, on its disk, with a normal 2 degrees off
    (a smooth surface's neighbor): seen from there the disk shows only its edge, but its exact
    rays meet it at t ~ 0 on either side as float rounding goes (a lone texel of the bench's
    4096^2 torus read 7x its neighbors, its twin 1x). OWN_PLANE skips such disks: none is
    drawn exactly, the light stays that of the floor's far part seen at 2 degrees, and kernel
    == twin; without the rule they are drawn."""
    from addon.core import gather_rules

    scene = make_scene([(quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 8), (0.5,) * 3, (1, 1, 1))])
    surfels, tree = _tree(scene, 3000)
    rng = np.random.default_rng(8)
    pick = rng.choice(surfels.count, 16, replace=False)
    angle = rng.uniform(0, 2 * np.pi, 16)
    along = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(16)])
    pos = surfels.position[pick] + 0.6 * surfels.radius[pick, None] * along
    tilt = np.radians(2.0)
    nrm = np.column_stack([np.sin(tilt) * along[:, :2], np.full(16, np.cos(tilt))])
    light = np.ones((surfels.count, 3), np.float32)
    counting = Gatherer(runtime, tree, counters=True)
    got = counting.gather(pos, nrm, light)[:, 0]
    near_with = counting.last_counters[:, 3].copy()
    ref = gather_reference(tree, pos[:4], nrm[:4], light)[:, 0]
    np.testing.assert_allclose(got[:4], ref, rtol=2e-3, atol=2e-4)
    assert got.max() < 0.05, got
    monkeypatch.setitem(gather_rules.RULES, "OWN_PLANE", 0)
    counting = Gatherer(runtime, tree, counters=True)
    counting.gather(pos, nrm, light)
    assert np.all(counting.last_counters[:, 3] > near_with)
