"""Spherical harmonics of projected area (`addon.core.sh`, docs/design.md section 3).

The basis is orthonormal; `clamped_cosine_sh` is the band-0..2 projection of A max(0, n . w)
(peak 1.0625 A, grazing +0.09375 A); the lobe-corrected evaluation is exact for flat clusters
and the two-sided one gives sum A_i |n_i . w| exactly for them. A closed cube is the worst case
for band 2: the two-sided evaluation is its best band-2 fit, a constant.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.sh import (
    CLAMPED_COSINE_BAND,
    band2_lobe,
    clamped_cosine_sh,
    eval_lobe_corrected,
    eval_two_sided,
    sh_basis,
)


def fibonacci_sphere(n: int) -> np.ndarray:
    """n nearly uniform unit directions (equal-area weights 4 pi / n)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)


def gauss_sphere(n_theta: int = 12, n_phi: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre in cos(theta) x uniform phi: exact for polynomials of degree < 2 n_theta
    and n_phi. Returns (directions (N, 3), weights (N,))."""
    z, wz = np.polynomial.legendre.leggauss(n_theta)
    phi = 2 * np.pi * (np.arange(n_phi) + 0.5) / n_phi
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1 - zz * zz)
    d = np.stack([r * np.cos(pp), r * np.sin(pp), zz], -1).reshape(-1, 3)
    w = np.repeat(wz, n_phi) * (2 * np.pi / n_phi)
    return d, w


def latlong_sphere(n_theta: int, n_phi: int) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint lat-long grid: directions (N, 3) and solid-angle weights (N,)."""
    th = np.pi * (np.arange(n_theta) + 0.5) / n_theta
    phi = 2 * np.pi * (np.arange(n_phi) + 0.5) / n_phi
    tt, pp = np.meshgrid(th, phi, indexing="ij")
    d = np.stack([np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt)], -1)
    w = np.sin(tt) * (np.pi / n_theta) * (2 * np.pi / n_phi)
    return d.reshape(-1, 3), w.reshape(-1)


def random_unit(rng, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("rule", ["gauss", "fibonacci"])
def test_basis_is_orthonormal(rule):
    """Integral of Y_i Y_j over the sphere = delta_ij (exact quadrature: 1e-12; Fibonacci
    points: 1e-3)."""
    if rule == "gauss":
        d, w = gauss_sphere()
        tol = 1e-12
    else:
        d = fibonacci_sphere(20000)
        w = np.full(len(d), 4 * np.pi / len(d))
        tol = 1e-3
    y = sh_basis(d)
    gram = (y * w[:, None]).T @ y
    np.testing.assert_allclose(gram, np.eye(9), atol=tol)


def test_basis_shape_and_bands():
    """sh_basis keeps leading dimensions; band l of Y is a homogeneous polynomial of degree l
    (Y(-w) = (-1)^l Y(w))."""
    rng = np.random.default_rng(0)
    w = random_unit(rng, 24).reshape(2, 3, 4, 3)
    y = sh_basis(w)
    assert y.shape == (2, 3, 4, 9)
    parity = np.array([1, -1, -1, -1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(sh_basis(-w), y * parity, atol=1e-15)


def test_clamped_cosine_is_the_band2_projection():
    """clamped_cosine_sh(n, A) equals the numerical projection of A max(0, n . w) onto the
    9 basis functions (fine lat-long quadrature, 1e-3)."""
    rng = np.random.default_rng(1)
    d, w = latlong_sphere(300, 600)
    y = sh_basis(d)
    for n, area in zip(random_unit(rng, 4), (1.0, 0.3, 2.5, 7.0)):
        f = area * np.maximum(0, d @ n)
        projected = (y * (f * w)[:, None]).sum(axis=0)
        np.testing.assert_allclose(clamped_cosine_sh(n, area), projected, atol=1e-3 * area)


def test_clamped_cosine_band2_error():
    """Reconstructed, the band-2 clamped cosine is A (1/4 + u/2 + 5/32 (3u^2 - 1)), u = n . w:
    1.0625 A at the peak, 0.09375 A at grazing, never more than 0.09375 A off A max(0, u)."""
    rng = np.random.default_rng(2)
    n = random_unit(rng, 1)[0]
    area = 1.7
    w = fibonacci_sphere(5000)
    u = w @ n
    approx = clamped_cosine_sh(n, area) @ sh_basis(w).T
    np.testing.assert_allclose(approx, area * (0.25 + 0.5 * u + 0.15625 * (3 * u * u - 1)),
                               atol=1e-12)
    np.testing.assert_allclose(band2_lobe(area * n, w), approx, atol=1e-12)
    peak = clamped_cosine_sh(n, area) @ sh_basis(n)
    assert peak == pytest.approx(1.0625 * area, rel=1e-12)
    err = approx - area * np.maximum(0, u)
    assert np.abs(err).max() <= 0.09375 * area + 1e-12
    grazing = np.cross(n, [1.0, 0, 0])
    grazing /= np.linalg.norm(grazing)
    assert clamped_cosine_sh(n, area) @ sh_basis(grazing) == pytest.approx(0.09375 * area)
    np.testing.assert_allclose(CLAMPED_COSINE_BAND[[0, 1, 4]], [np.pi, 2 * np.pi / 3, np.pi / 4])


def _flat_cluster(rng, count: int, normal: np.ndarray):
    area = rng.uniform(0.01, 2.0, count)
    coeffs = clamped_cosine_sh(np.repeat(normal[None], count, 0), area).sum(axis=0)
    vector = (area[:, None] * normal).sum(axis=0)
    # Node records store float32: the exactness must survive that.
    return area.sum(), coeffs.astype(np.float32), vector.astype(np.float32)


@pytest.mark.parametrize("count", [1, 2, 50])
def test_lobe_corrected_exact_for_flat_clusters(count):
    """A single surfel or any flat cluster (same normal): eval_lobe_corrected = sum A max(0,
    n . w) in every direction (1e-5 of the area), from float32 node coefficients."""
    rng = np.random.default_rng(count)
    w = fibonacci_sphere(4000)
    for n in random_unit(rng, 5):
        total, coeffs, vector = _flat_cluster(rng, count, n)
        got = eval_lobe_corrected(coeffs, vector, w)
        np.testing.assert_allclose(got, total * np.maximum(0, w @ n), atol=1e-5 * total)


@pytest.mark.parametrize("count", [1, 2, 50])
def test_two_sided_exact_for_flat_clusters(count):
    """Flat clusters: eval_two_sided = sum A |n . w| in every direction (1e-5 of the area)."""
    rng = np.random.default_rng(10 + count)
    w = fibonacci_sphere(4000)
    for n in random_unit(rng, 5):
        total, coeffs, vector = _flat_cluster(rng, count, n)
        got = eval_two_sided(coeffs, vector, w)
        np.testing.assert_allclose(got, total * np.abs(w @ n), atol=1e-5 * total)


def test_two_sided_is_even_for_any_cluster():
    """eval_two_sided(w) = eval_two_sided(-w) for arbitrary (non-flat) clusters."""
    rng = np.random.default_rng(3)
    w = fibonacci_sphere(2000)
    for _ in range(5):
        normals = random_unit(rng, 30)
        area = rng.uniform(0.1, 1.0, 30)
        coeffs = clamped_cosine_sh(normals, area).sum(axis=0)
        vector = (area[:, None] * normals).sum(axis=0)
        np.testing.assert_allclose(eval_two_sided(coeffs, vector, w),
                                   eval_two_sided(coeffs, vector, -w), atol=1e-12)


def test_zero_area_vector_is_safe():
    """A cluster whose area vector is zero (no lobe) evaluates the SH part alone, finite."""
    w = fibonacci_sphere(100)
    coeffs = clamped_cosine_sh(np.array([[0, 0, 1.0], [0, 0, -1.0]]), np.ones(2)).sum(axis=0)
    y = sh_basis(w)
    one_sided = eval_lobe_corrected(coeffs, np.zeros(3), w)
    two_sided = eval_two_sided(coeffs, np.zeros(3), w)
    assert np.all(np.isfinite(one_sided)) and np.all(np.isfinite(two_sided))
    np.testing.assert_allclose(one_sided, y @ coeffs, atol=1e-12)
    even = [0, 4, 5, 6, 7, 8]
    np.testing.assert_allclose(two_sided, 2 * y[:, even] @ coeffs[even], atol=1e-12)


def test_closed_cube_two_sided_area():
    """Six unit faces of a cube: true two-sided area 2 (|wx| + |wy| + |wz|) (2 x silhouette,
    from 2 to 2 sqrt 3). Band 2 of that is the constant 3 (cubic symmetry kills band 2 and the
    area vector is 0), so eval_two_sided returns 3: exact on average over the sphere, at most
    1 (50%, along the axes) off. Prints the max error."""
    normals = np.concatenate([np.eye(3), -np.eye(3)])
    coeffs = clamped_cosine_sh(normals, np.ones(6)).sum(axis=0)
    vector = normals.sum(axis=0)
    d, wq = latlong_sphere(400, 800)
    got = eval_two_sided(coeffs, vector, d)
    true = np.abs(d) @ np.ones(3) * 2
    err = got - true
    print(f"closed cube: max |error| {np.abs(err).max():.4f} "
          f"(relative {np.abs(err / true).max():.3f})")
    np.testing.assert_allclose(got, 3.0, atol=1e-12)
    assert (err * wq).sum() == pytest.approx(0, abs=1e-3 * 4 * np.pi)
    assert np.abs(err / true).max() <= 0.5 + 1e-9
    # The best least-squares band-0..2 fit of the truth is that same constant.
    y = sh_basis(d)
    fit = (y * (true * wq)[:, None]).sum(axis=0)
    np.testing.assert_allclose(fit @ sh_basis(d).T, got, atol=1e-3)


def test_cube_of_many_surfels_matches_six_faces():
    """Splitting each face into many surfels changes nothing (linearity of the projection)."""
    rng = np.random.default_rng(4)
    normals = np.repeat(np.concatenate([np.eye(3), -np.eye(3)]), 16, axis=0)
    area = rng.dirichlet(np.ones(16), 6).reshape(-1)
    coeffs = clamped_cosine_sh(normals, area).sum(axis=0)
    six = clamped_cosine_sh(np.concatenate([np.eye(3), -np.eye(3)]), np.ones(6)).sum(axis=0)
    np.testing.assert_allclose(coeffs, six, atol=1e-12)
