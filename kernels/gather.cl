/* Point-based gather: one work-item per receiver, stack traversal of the cluster tree into
 * the receiver's raster cube (raster.h), then the cosine-weighted integral.
 *
 * Per node: cull it if its box lies below the receiver's tangent plane; if the receiver is
 * outside the node's bounding sphere and the node's solid angle A(w) / r^2 (two-sided projected
 * area toward the receiver: back faces emit nothing but still occlude) is below
 * max_solid_angle, splat it as one square of color P(w) / A(w); else open it (children, or a
 * leaf's surfels; back-facing surfels are drawn black). Surfels closer than NEAR_RADII
 * radii, or covering more than NEAR_OMEGA sr, are drawn exactly (ray per subpixel against the
 * disk) so corners do not leak; the others are squares too. Result: E / pi per receiver.
 * addon/core/gather_reference.py is the numpy twin.
 */
#include "records.h"
#include "sh.h"
#include "raster.h"

#ifndef STACK_SIZE
#define STACK_SIZE 64
#endif
#ifndef NEAR_RADII
#define NEAR_RADII 4.0f
#endif
#ifndef NEAR_OMEGA
#define NEAR_OMEGA (2.0f * PIX_D * PIX_D)
#endif

#ifndef SPHERE_FACTOR
#define SPHERE_FACTOR 4.0f
#endif

#ifndef PBGI_COMPLETENESS
#define PBGI_COMPLETENESS 0
#endif

#define ERROR_STACK_OVERFLOW 1

/* Tangent frame of a unit normal (Duff et al. 2017); the numpy twin uses the same formula. */
inline void tangent_frame(float3 n, float3 *t, float3 *b)
{
    float s = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (s + n.z);
    float c = n.x * n.y * a;
    *t = (float3)(1.0f + s * n.x * n.x * a, s * c, -s * n.x);
    *b = (float3)(c, s + n.y * n.y * a, -n.y);
}

inline void draw_surfel(raster_cube *rc, __global const pbgi_surfel *s, float3 radiance,
                        float3 x, float3 T, float3 B, float3 N,
                        __constant const float *pixel_solid_angle)
{
    float3 p = vload3(0, s->position);
    float3 n = vload3(0, s->normal);
    float r = s->radius;
    float3 c = p - x;
    float d2 = dot(c, c);
    if (d2 <= 0.0f)
        return;
    float d = sqrt(d2);
    float cos_emit = -dot(n, c) / d;
    if (cos_emit < 0.0f) { /* back-facing: sends nothing this way, but hides what is behind */
        cos_emit = -cos_emit;
        radiance = (float3)(0.0f);
    }
    float nn = dot(n, N);
    if (dot(N, c) + r * sqrt(fmax(0.0f, 1.0f - nn * nn)) <= 0.0f)
        return; /* entirely below the tangent plane */
    float omega = s->area * cos_emit / d2;
    float3 cl = (float3)(dot(c, T), dot(c, B), dot(c, N));
    if (d < NEAR_RADII * r || omega > NEAR_OMEGA) {
        float3 nl = (float3)(dot(n, T), dot(n, B), dot(n, N));
        splat_disk(rc, cl, nl, r, radiance);
    } else if (cl.z > 0.0f) {
        splat_square(rc, cl / d, omega, radiance, d, r * sqrt(fmax(0.0f, 1.0f - cos_emit * cos_emit)),
                     pixel_solid_angle);
    }
}

__kernel void gather(const int first, const int count,
                     __global const float *receiver_position, /* 3 * R */
                     __global const float *receiver_normal,   /* 3 * R */
                     __global const pbgi_node *nodes,
                     __global const float *node_power,        /* K * 3 * PBGI_POWER_TERMS */
                     __global const pbgi_surfel *surfels,     /* tree order */
                     __global const float *surfel_radiance,   /* 3 * S, tree order */
                     __constant const float *pixel_weight,    /* 2 * NPIX: cos-weighted, then plain sr */
                     const float max_solid_angle, const float offset,
                     __global float *out,                     /* 3 * count: E / pi */
                     __global int *error)
{
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int r = first + gid;
    float3 N = normalize(vload3(r, receiver_normal));
    float3 x = vload3(r, receiver_position) + offset * N;
    float3 T, B;
    tangent_frame(N, &T, &B);

    raster_cube rc;
    raster_clear(&rc);
#if PBGI_COMPLETENESS
    float completeness = 0.0f;
#endif

    int stack[STACK_SIZE];
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        int ni = stack[--sp];
        __global const pbgi_node *nd = nodes + ni;
        float3 lo = vload3(0, nd->lo), hi = vload3(0, nd->hi);
        float3 bc = 0.5f * (lo + hi), he = 0.5f * (hi - lo);
#if !PBGI_COMPLETENESS
        if (dot(N, bc - x) + dot(fabs(N), he) <= 0.0f)
            continue; /* below the tangent plane */
#endif
        bool inside = all(x >= lo) && all(x <= hi);
        float3 dv = vload3(0, nd->center) - x;
        float dist2 = dot(dv, dv);
        if (!inside && dist2 > dot(he, he)) {
            float dist = sqrt(dist2);
            float3 w = -dv / dist;
            float y[PBGI_SH_COEFFS];
            sh_basis(w, y);
            float area = sh_eval_two_sided(y, nd->sh_area, vload3(0, nd->area_vector), w);
#if PBGI_COMPLETENESS
            area = fmax(area, 1e-30f);
#endif
            if (area <= 0.0f)
                continue; /* edge-on: it neither shines nor hides anything */
            float omega = area / dist2;
            /* The bounding sphere must be small too: a thin node that mixes surfaces at
             * different depths has a small projected area but must not become one splat. */
            float sphere = M_PI_F * dot(he, he) / dist2;
            if (omega < max_solid_angle && sphere < SPHERE_FACTOR * max_solid_angle) {
                __global const float *pw = node_power + 3 * PBGI_POWER_TERMS * ni;
                float3 pc = (float3)(
                    sh_eval_lobe(y, pw, vload3(0, pw + 9), w),
                    sh_eval_lobe(y, pw + PBGI_POWER_TERMS, vload3(0, pw + PBGI_POWER_TERMS + 9), w),
                    sh_eval_lobe(y, pw + 2 * PBGI_POWER_TERMS,
                                 vload3(0, pw + 2 * PBGI_POWER_TERMS + 9), w));
#if PBGI_COMPLETENESS
                completeness += nd->sh_area[0] / (M_PI_F * 0.28209479177387814f);
                continue;
#endif
                float3 u = (float3)(-dot(w, T), -dot(w, B), -dot(w, N));
                if (u.z > 0.0f)
                    splat_square(&rc, u, omega, fmax(pc, 0.0f) / area, dist, dot(fabs(w), he),
                                 pixel_weight + NPIX);
                continue;
            }
        }
        if (nd->first_child >= 0) {
            if (sp + 2 > STACK_SIZE) {
                atomic_or(error, ERROR_STACK_OVERFLOW);
                break;
            }
            stack[sp++] = nd->first_child + 1;
            stack[sp++] = nd->first_child;
            continue;
        }
        int end = nd->surfel_begin + nd->surfel_count;
#if PBGI_COMPLETENESS
        for (int s = nd->surfel_begin; s < end; ++s)
            completeness += surfels[s].area;
        continue;
#endif
        for (int s = nd->surfel_begin; s < end; ++s)
            draw_surfel(&rc, surfels + s, vload3(s, surfel_radiance), x, T, B, N,
                        pixel_weight + NPIX);
    }
#if PBGI_COMPLETENESS
    /* Test mode: the total area of everything the traversal reached, culling off; it must be
     * the total surfel area at every receiver (each surfel counted exactly once). */
    vstore3((float3)(completeness), gid, out);
    return;
#endif
    float3 e = raster_integrate(&rc, pixel_weight) * M_1_PI_F;
    vstore3(e, gid, out);
}
