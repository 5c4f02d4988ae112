/* Real spherical harmonics, bands 0..2, the one place their order and normalization live.
 * Order: Y00, Y1-1 (y), Y10 (z), Y11 (x), Y2-2 (xy), Y2-1 (yz), Y20, Y21 (xz), Y22 (x^2-y^2).
 * addon/core/sh.py is the numpy twin. */
#ifndef PBGI_SH_H
#define PBGI_SH_H

inline void sh_basis(float3 d, float *y)
{
    y[0] = 0.28209479177387814f;
    y[1] = 0.4886025119029199f * d.y;
    y[2] = 0.4886025119029199f * d.z;
    y[3] = 0.4886025119029199f * d.x;
    y[4] = 1.0925484305920792f * d.x * d.y;
    y[5] = 1.0925484305920792f * d.y * d.z;
    y[6] = 0.31539156525252005f * (3.0f * d.z * d.z - 1.0f);
    y[7] = 1.0925484305920792f * d.x * d.z;
    y[8] = 0.5462742152960396f * (d.x * d.x - d.y * d.y);
}

/* A lobe-corrected SH evaluation: sum(c * y) + max(0, v . w) - band2(v, w), where band2 is the
 * band-0..2 projection of the clamped cosine lobe |v| max(0, v^ . w). For a flat cluster the SH
 * terms equal band2 and the result is the exact max(0, v . w), without the +6% ringing of a
 * band-2 clamped cosine at its peak; for a closed cluster (v = 0) it is plain SH. */
inline float sh_eval_lobe(const float *y, const float *c, float3 v, float3 w)
{
    float e = 0.0f;
    for (int k = 0; k < 9; ++k)
        e += c[k] * y[k];
    float m = length(v);
    if (m > 0.0f) {
        float u = dot(v, w);
        e += fmax(u, 0.0f) - (0.25f * m + 0.5f * u + 0.15625f * (3.0f * u * u / m - m));
    }
    return e;
}

/* Two-sided area sum_i A_i |n_i . w| from the one-sided coefficients: max(0, x) = (|x| + x) / 2,
 * the SH of |x| has only even bands and that of x only band 1, so doubling bands 0 and 2 gives
 * the two-sided SH; the dominant lobe is corrected exactly as in sh_eval_lobe. Back faces do not
 * shine toward the viewer but they do hide what lies behind them: coverage uses this area. */
inline float sh_eval_two_sided(const float *y, const float *c, float3 v, float3 w)
{
    float e = c[0] * y[0];
    for (int k = 4; k < 9; ++k)
        e += c[k] * y[k];
    e *= 2.0f;
    float m = length(v);
    if (m > 0.0f) {
        float u = dot(v, w);
        e += fabs(u) - 2.0f * (0.25f * m + 0.15625f * (3.0f * u * u / m - m));
    }
    return e;
}

#endif
