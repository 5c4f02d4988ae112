"""The image target's texels on the device (addon/core/texels_device.py, kernels/texels.cl)
against their numpy twins in addon/core/texels.py: the same texels, triangles, barycentrics,
flags and counts on random and adversarial UV meshes; the same receivers and margin; the
UVTooLarge refusal, cancel between launches, bands, and the fallback where the device fails."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core import cl_runtime, texels_device
from addon.core.errors import BakeCancelled, DeviceError
from addon.core.texels import UVTooLarge, extend_margin, rasterize_uv, texel_receivers
from addon.core.texels_device import (
    extend_margin_device,
    extend_margin_on,
    kernel_defines,
    rasterize_uv_device,
    rasterize_uv_on,
    texel_receivers_device,
)


def grid(n: int, lo=(0.0, 0.0), hi=(1.0, 1.0), flip: bool = False) -> np.ndarray:
    """An n x n grid of quads over [lo, hi], two triangles each (sharing edges), float64."""
    u = np.linspace(lo[0], hi[0], n + 1)
    v = np.linspace(lo[1], hi[1], n + 1)
    i, j = (a.reshape(-1) for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))
    p = lambda a, b: np.stack([u[a], v[b]], -1)  # noqa: E731
    first = [p(i, j), p(i + 1, j), p(i + 1, j + 1)]
    second = [p(i, j), p(i + 1, j + 1), p(i, j + 1)]
    if flip:  # the other winding
        first, second = first[::-1], second[::-1]
    return np.concatenate([np.stack(first, 1), np.stack(second, 1)])


def fan(center, radius: float, count: int) -> np.ndarray:
    """`count` triangles around `center` sharing it and their side edges."""
    t = 2 * np.pi * np.arange(count + 1) / count
    rim = np.stack([np.cos(t), np.sin(t)], -1) * radius + center
    c = np.broadcast_to(np.asarray(center, float), (count, 2))
    return np.stack([c, rim[:-1], rim[1:]], 1)


def islands(size: int) -> np.ndarray:
    """3 x 3 islands of shared-edge grids with gaps: borders and touched-only texels."""
    parts = []
    for a in range(3):
        for b in range(3):
            lo = (a / 3 + 0.02, b / 3 + 0.03)
            parts.append(grid(5, lo, (lo[0] + 0.27, lo[1] + 0.25), flip=(a + b) % 2 == 1))
    return np.concatenate(parts)


def on_texel_grid(size: int, rng) -> np.ndarray:
    """Triangles whose corners lie on texel corners and centers: edges through centers, so
    scores are exactly 0 and the "last wins" and tie rules decide."""
    k = rng.integers(0, 2 * size + 1, (80, 3, 2)) / (2 * size)
    return np.concatenate([k, grid(4, (0.5 / size, 0.5 / size), (1 - 1.5 / size, 0.5))])


def cases():
    rng = np.random.default_rng(7)
    out = []
    for size in (7, 64, 256):
        out.append((f"random-{size}", rng.uniform(0, 1, (120, 3, 2)), size))
        small = rng.uniform(0, 0.08, (150, 3, 2)) + rng.uniform(0, 0.92, (150, 1, 2))
        out.append((f"small-{size}", small, size))
        out.append((f"grid-{size}", grid(9, (0.1, 0.05), (0.93, 0.88)), size))
        out.append((f"fans-{size}", np.concatenate([fan((0.3, 0.4), 0.25, 17),
                                                    fan((0.7, 0.7), 0.2, 5)]), size))
        out.append((f"islands-{size}", islands(size), size))
        out.append((f"texel-grid-{size}", on_texel_grid(size, rng), size))
    slivers = np.array([[[0.1, 0.5], [0.9, 0.5], [0.9, 0.5004]],
                        [[0.2, 0.1], [0.2004, 0.9], [0.2, 0.9]],
                        [[0.05, 0.05], [0.95, 0.9], [0.95, 0.9003]]])
    out.append(("slivers", np.concatenate([slivers, rng.uniform(0, 1, (20, 3, 2))]), 64))
    base = rng.uniform(0.1, 0.9, (30, 3, 2))
    # Overlaps: repeats, shifted copies, and a big triangle under small ones (the bigger box
    # is tested last, so it takes the shared centers whatever the indices).
    big = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    out.append(("overlaps", np.concatenate([base, base[:10], base[5:15] + 0.01, big]), 64))
    out.append(("overlaps-big-first", np.concatenate([big, base]), 32))
    # UVs outside 0..1: whole tiles away, across the tile border, boxes wider than the image.
    wrap = np.concatenate([base + [1.0, -2.0], base[:8] + [0.55, 0.6],
                           rng.uniform(-1.2, 2.3, (6, 3, 2))])
    out.append(("wrap", wrap, 64))
    out.append(("wrap-7", rng.uniform(-1.5, 2.5, (12, 3, 2)), 7))
    degenerate = np.array([[[0.1, 0.1], [0.5, 0.5], [0.9, 0.9]], [[0.3, 0.3]] * 3,
                           [[0.2, 0.7], [0.2, 0.7], [0.6, 0.1]]])
    out.append(("degenerate", np.concatenate([degenerate, base[:5], degenerate]), 64))
    out.append(("only-degenerate", degenerate, 16))
    out.append(("empty", np.zeros((0, 3, 2)), 8))
    return out


def assert_same_coverage(got, want) -> None:
    assert got.size == want.size and got.count == want.count
    np.testing.assert_array_equal(got.texel, want.texel)
    np.testing.assert_array_equal(got.triangle, want.triangle)
    np.testing.assert_array_equal(got.center_covered, want.center_covered)
    np.testing.assert_allclose(got.bary, want.bary, rtol=0, atol=1e-5)
    assert (got.overlap_texels, got.degenerate_triangles, got.wrapped_triangles) == (
        want.overlap_texels, want.degenerate_triangles, want.wrapped_triangles)
    assert got.texel.dtype == np.int64 and got.triangle.dtype == np.int64
    assert got.bary.dtype == np.float64 and got.bary.shape == (got.count, 3)


@pytest.mark.parametrize("name,uv,size", cases(), ids=[c[0] for c in cases()])
def test_device_rasterization_equals_the_twin(runtime, name, uv, size):
    want = rasterize_uv(uv, size)
    assert_same_coverage(rasterize_uv_device(runtime, uv, size), want)


def test_the_cases_exercise_every_rule():
    """The meshes above reach what the rules are about (else the comparison proves little)."""
    by_name = {name: rasterize_uv(uv, size) for name, uv, size in cases()}
    assert by_name["overlaps"].overlap_texels > 100
    assert by_name["wrap"].wrapped_triangles > 10 and by_name["degenerate"].degenerate_triangles
    assert all((~by_name[f"islands-{s}"].center_covered).any() for s in (7, 64, 256))
    # The big triangle (row 0, but last in test order: the largest box) holds every center
    # it covers, though smaller triangles of higher rows cover many of them too.
    name, uv, size = next(c for c in cases() if c[0] == "overlaps-big-first")
    alone = rasterize_uv(uv[:1], size)
    mine = np.isin(by_name[name].texel, alone.texel[alone.center_covered])
    assert mine.sum() == alone.center_covered.sum() and by_name[name].overlap_texels > 100
    assert np.all(by_name[name].triangle[mine] == 0)


def test_bands_and_small_launches_give_the_same_texels(runtime, monkeypatch):
    """Several bands of rows and many launches (the paths big images take) change nothing."""
    uv = np.concatenate([islands(128), grid(6, (-0.3, 0.6), (0.4, 1.3))])
    want = rasterize_uv(uv, 128)
    monkeypatch.setattr(texels_device, "MAX_BAND_TEXELS", 128 * 37)
    monkeypatch.setattr(texels_device, "ITEMS_PER_LAUNCH", 100)
    monkeypatch.setattr(texels_device, "ITEMS_PER_LAUNCH_GPU", 100)
    assert_same_coverage(rasterize_uv_device(runtime, uv, 128), want)


def test_uvs_far_outside_are_refused_like_the_twin(runtime):
    tri = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]) * 1e4
    with pytest.raises(UVTooLarge, match="Pack Islands"):
        rasterize_uv_device(runtime, tri, 256)
    with pytest.raises(ValueError, match="uv"):
        rasterize_uv_device(runtime, np.full((1, 3, 2), np.nan), 8)
    with pytest.raises(ValueError, match="size"):
        rasterize_uv_device(runtime, tri, 0)


def test_cancel_is_asked_between_launches(runtime, monkeypatch):
    monkeypatch.setattr(texels_device, "ITEMS_PER_LAUNCH", 50)
    monkeypatch.setattr(texels_device, "ITEMS_PER_LAUNCH_GPU", 50)
    asked = []

    def cancel_third():
        asked.append(1)
        return len(asked) >= 3

    with pytest.raises(BakeCancelled):
        rasterize_uv_device(runtime, islands(64), 64, cancel=cancel_third)
    assert len(asked) == 3
    with pytest.raises(BakeCancelled):
        texel_receivers_device(runtime, rasterize_uv(islands(16), 16), *_world(islands(16)),
                               cancel=lambda: True)


def _world(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A curved surface over the UVs (z from u and v) with smooth corner normals, some of them
    leaning far from their faces (so both geometric-normal cases occur)."""
    u, v = uv[..., 0], uv[..., 1]
    pos = np.stack([u * 2.0, v * 1.5, 0.3 * np.sin(3 * u) * np.cos(2 * v)], -1)
    nrm = np.stack([-0.9 * np.cos(3 * u) * np.cos(2 * v), 0.6 * np.sin(3 * u) * np.sin(2 * v),
                    np.ones_like(u)], -1)
    nrm[::7, 0] *= 6.0
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    return pos.astype(np.float32), nrm.astype(np.float32)


@pytest.mark.parametrize("clearance", [0.0, 0.01, 1.0])
def test_device_receivers_equal_the_twin(runtime, clearance):
    uv = np.concatenate([islands(96), grid(3, (0.2, 0.2), (0.21, 0.4))])  # and thin ones
    cov = rasterize_uv(uv, 96)
    pos, nrm = _world(uv)
    want = texel_receivers(cov, pos, nrm, min_edge_distance=clearance)
    got = texel_receivers_device(runtime, cov, pos, nrm, min_edge_distance=clearance)
    np.testing.assert_allclose(got.position, want.position, rtol=0, atol=2e-6)
    np.testing.assert_allclose(got.normal, want.normal, rtol=0, atol=2e-6)
    np.testing.assert_allclose(got.geometric_normal, want.geometric_normal, rtol=0, atol=2e-6)
    split = np.any(want.geometric_normal != want.normal, axis=1)
    assert split.any() and (~split).any()
    np.testing.assert_array_equal(got.albedo, want.albedo)
    np.testing.assert_array_equal(got.inset, want.inset)


@pytest.mark.parametrize("channels,margin", [(3, 5), (1, 3), (4, 40)])
def test_device_margin_equals_the_twin(runtime, channels, margin):
    rng = np.random.default_rng(channels)
    size = 48
    cov = rasterize_uv(islands(size), size)
    values = rng.uniform(-1, 3, (size, size, channels)).astype(np.float32)
    if channels == 1:
        values = values[..., 0]
    want = extend_margin(values, cov.mask(), margin)
    got = extend_margin_device(runtime, values, cov.mask(), margin)
    assert got.shape == want.shape and got.dtype == np.float32
    if kernel_defines(runtime)["TEXEL_DOUBLE"]:
        np.testing.assert_array_equal(got, want)
    else:
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    assert not np.array_equal(want, values)  # the margin did change texels


def test_margin_edge_cases_equal_the_twin(runtime):
    values = np.arange(24, dtype=np.float32).reshape(4, 6)
    for filled in (np.zeros((4, 6), bool), np.ones((4, 6), bool)):
        np.testing.assert_array_equal(extend_margin_device(runtime, values, filled, 3), values)
    filled = np.zeros((4, 6), bool)
    filled[0, 0] = True
    np.testing.assert_array_equal(extend_margin_device(runtime, values, filled, 0), values)
    np.testing.assert_array_equal(extend_margin_device(runtime, values, filled, 9),
                                  extend_margin(values, filled, 9))


def test_a_failing_device_falls_back_to_the_twins(runtime, monkeypatch):
    """What the add-on calls (the *_on helpers): a launch fault is a DeviceError inside, and
    the numpy twins give the result."""
    uv = islands(32)
    monkeypatch.setattr(cl_runtime, "_FAULTS", f"launch:{runtime.info.id}")
    with pytest.raises(DeviceError, match="texel_cover"):
        rasterize_uv_device(runtime, uv, 32)
    assert_same_coverage(rasterize_uv_on(runtime, uv, 32), rasterize_uv(uv, 32))
    values = np.zeros((32, 32), np.float32)
    mask = rasterize_uv(uv, 32).mask()
    values[mask] = 1.0
    np.testing.assert_array_equal(extend_margin_on(runtime, values, mask, 2),
                                  extend_margin(values, mask, 2))
    assert_same_coverage(rasterize_uv_on(None, uv, 32), rasterize_uv(uv, 32))


def test_texel_constants_have_one_home():
    """texels.cl defines none of its options itself: they come from kernel_defines."""
    text = (cl_runtime.KERNEL_DIR / "texels.cl").read_text()
    for name in ("TEXEL_CHUNK", "TEXEL_SEGMENT", "OVERLAP_EPS", "TEXEL_NONE", "BORDER_NONE",
                 "SCORE_NONE", "NORMAL_MIN_LENGTH", "DIVISION_FLOOR", "GEO_SPLIT_COS",
                 "FACE_NORMAL_MIN_SQUARED", "MARGIN_UNFILLED"):
        assert f"#define {name}" not in text, name
        assert f"defined({name})" in text, name
