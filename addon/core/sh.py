"""Real spherical harmonics, bands 0..2 (numpy twin of kernels/sh.h).

A surfel of area A and normal n has projected area A * max(0, n . w) toward direction w; its SH
projection is A * Ahat_l * Y_lm(n) with the clamped-cosine constants Ahat = (pi, 2pi/3, pi/4)
(Ramamoorthi and Hanrahan 2001). Sums of these are node summaries; evaluating them at w gives
the node's projected area (and, weighted by radiance, its emitted power) toward w.
"""

from __future__ import annotations

import numpy as np

CLAMPED_COSINE_BAND = np.array([np.pi, 2 * np.pi / 3, 2 * np.pi / 3, 2 * np.pi / 3,
                                np.pi / 4, np.pi / 4, np.pi / 4, np.pi / 4, np.pi / 4])


def sh_basis(d: np.ndarray) -> np.ndarray:
    """Basis values float64 (..., 9) at unit directions `d` (..., 3)."""
    d = np.asarray(d, np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([
        np.full_like(x, 0.28209479177387814),
        0.4886025119029199 * y,
        0.4886025119029199 * z,
        0.4886025119029199 * x,
        1.0925484305920792 * x * y,
        1.0925484305920792 * y * z,
        0.31539156525252005 * (3 * z * z - 1),
        1.0925484305920792 * x * z,
        0.5462742152960396 * (x * x - y * y),
    ], axis=-1)


def clamped_cosine_sh(normal: np.ndarray, area: np.ndarray) -> np.ndarray:
    """SH (..., 9) of area * max(0, normal . w) as a function of w."""
    return np.asarray(area, np.float64)[..., None] * CLAMPED_COSINE_BAND * sh_basis(normal)


def band2_lobe(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Band 0..2 SH projection of |v| max(0, v^ . w), evaluated at w. float64 (...)."""
    v, w = np.asarray(v, np.float64), np.asarray(w, np.float64)
    m = np.linalg.norm(v, axis=-1)
    u = np.sum(v * w, axis=-1)
    safe = np.where(m > 0, m, 1.0)
    return np.where(m > 0, 0.25 * m + 0.5 * u + 0.15625 * (3 * u * u / safe - m), 0.0)


def eval_lobe_corrected(coeffs: np.ndarray, vector: np.ndarray, w: np.ndarray) -> np.ndarray:
    """sum(coeffs * Y(w)) + max(0, vector . w) - band2_lobe(vector, w) (see kernels/sh.h)."""
    y = sh_basis(w)
    u = np.sum(np.asarray(vector, np.float64) * w, axis=-1)
    return np.sum(coeffs * y, axis=-1) + np.maximum(u, 0) - band2_lobe(vector, w)


def eval_two_sided(coeffs: np.ndarray, vector: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Two-sided area sum_i A_i |n_i . w| from one-sided coefficients (see kernels/sh.h)."""
    y = sh_basis(w)
    c = np.asarray(coeffs, np.float64)
    even = 2 * (c[..., 0] * y[..., 0] + np.sum(c[..., 4:] * y[..., 4:], axis=-1))
    v = np.asarray(vector, np.float64)
    m = np.linalg.norm(v, axis=-1)
    u = np.sum(v * w, axis=-1)
    safe = np.where(m > 0, m, 1.0)
    lobe = np.where(m > 0, np.abs(u) - 2 * (0.25 * m + 0.15625 * (3 * u * u / safe - m)), 0.0)
    return even + lobe
