/* Direct light at points (surfels or receivers), with shadow rays through the triangle BVH.
 *
 * Output per point: E / pi in RGB (E = irradiance from lamps and world), the radiance a white
 * Lambertian surface would reflect (docs/design.md section 0). addon/core/direct.py drives it and
 * holds the numpy twin `direct_light_reference`, which follows this file step by step.
 *
 * Every light is "exact unshadowed irradiance x weighted visible fraction":
 *   - point/spot: E = I cos / d^2 with I = P / (4 pi). With a `radius`, by default (Blender's
 *     "Soft Falloff") the light is a disk of that radius facing the point, E = I cos /
 *     (d^2 + r^2), shadowed by stratified points on the disk; as a sphere (flag) lit from
 *     outside it gives I cos / d^2, shadowed by stratified directions in the cone it subtends.
 *     Weights are receiver cosines (x light cosine / t^2 on the disk) x spot attenuation.
 *   - sun: E = S cos; soft shadows from stratified directions in the cone of `sun_half_angle`.
 *   - area (rectangle, ellipse): radiance L = P / (pi A) from the emitting side only; E from
 *     Lambert's polygon formula clipped to the receiver's upper hemisphere (an ellipse is an
 *     equal-area AREA_NGON-gon), so large, close lights are exact; visibility from stratified
 *     points on the shape weighted by cos_r cos_l / r^2.
 *   - world: constant radiance times the fraction of cosine-distributed stratified rays that
 *     escape.
 * Samples are a Hammersley set rotated (Cranley-Patterson) by a hash of the point's position and
 * the light index: deterministic, independent of batching, noise-free looking.
 *
 * Options (-D): PBGI_LIGHT_* (addon/core/scene.py), BVH_STACK_SIZE, AREA_NGON,
 *   SPOT_RINGS, SPOT_SECTORS.
 */
#include "bvh.h"
#include "frame.h"

#if !defined(PBGI_LIGHT_POINT) || !defined(PBGI_LIGHT_SPOT) || !defined(PBGI_LIGHT_SUN) || \
    !defined(PBGI_LIGHT_AREA_RECT) || !defined(PBGI_LIGHT_AREA_DISK) || \
    !defined(PBGI_LIGHT_TRIANGLE) || !defined(PBGI_LIGHT_FLAG_TWO_SIDED)
#error "direct.cl needs -DPBGI_LIGHT_* from addon/core/scene.py"
#endif

/* The integration constants (AREA_NGON, SPOT_RINGS, SPOT_SECTORS, AREA_SMALL: lights smaller
 * than this fraction of their distance use the point form of the irradiance, the polygon
 * formula losing float32 precision there) and PBGI_RAY_FAR come from addon/core/direct.py
 * kernel_defines(), their one home (the numpy twin uses the same). */
#if !defined(AREA_NGON) || !defined(SPOT_RINGS) || !defined(SPOT_SECTORS) || \
    !defined(AREA_SMALL) || !defined(PBGI_RAY_FAR)
#error "direct.cl needs AREA_NGON, SPOT_*, AREA_SMALL and PBGI_RAY_FAR from addon/core/direct.py"
#endif

#define PBGI_PI 3.14159265358979f

/* Mirrors addon/core/direct.py LIGHT_RECORD_DTYPE (checked by direct_light_layout). */
typedef struct {
    float position[3];
    int kind;
    float direction[3];
    float radius;
    float axis_u[3];
    float spot_cos_half;
    float axis_v[3];
    float spot_smooth;
    float power[3];
    float sun_half_angle;
    int flags;   /* PBGI_LIGHT_FLAG_* */
} LightRecord;

/* PBGI_LIGHT_FLAG_SPHERE (records.py, as -D): point/spot with radius is a sphere (Blender's
 * "Soft Falloff" off) instead of the default facing disk (Cycles kernel/light/spot.h:
 * `is_sphere`). */

static inline float3 f3(const float *v)
{
    return (float3)(v[0], v[1], v[2]);
}

static inline float3 f3g(const __global float *v)
{
    return (float3)(v[0], v[1], v[2]);
}

/* lowbias32 integer hash (Chris Wellons): cheap and well mixed. */
static inline uint hash_u32(uint x)
{
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

static inline uint point_seed(float3 p)
{
    return hash_u32(as_uint(p.x) ^ hash_u32(as_uint(p.y) ^ hash_u32(as_uint(p.z))));
}

/* Per (point, light) toroidal shift of the sample set, in [0, 1)^2. */
static inline float2 sample_rotation(uint seed, int light)
{
    const uint h1 = hash_u32(seed ^ (0x9e3779b9u * (uint)(light + 1)));
    const uint h2 = hash_u32(h1 ^ 0x68bc21ebu);
    return (float2)((float)(h1 >> 8), (float)(h2 >> 8)) * (1.0f / 16777216.0f);
}

static inline float radical_inverse2(uint i)
{
    /* Bit reversal; the top 24 bits are exact in float32. */
    i = (i << 16) | (i >> 16);
    i = ((i & 0x00ff00ffu) << 8) | ((i & 0xff00ff00u) >> 8);
    i = ((i & 0x0f0f0f0fu) << 4) | ((i & 0xf0f0f0f0u) >> 4);
    i = ((i & 0x33333333u) << 2) | ((i & 0xccccccccu) >> 2);
    i = ((i & 0x55555555u) << 1) | ((i & 0xaaaaaaaau) >> 1);
    return (float)(i >> 8) * (1.0f / 16777216.0f);
}

/* Sample k of n in [0, 1)^2: Hammersley, shifted by `rot` modulo 1. */
static inline float2 sample2(int k, int n, float2 rot)
{
    float a = ((float)k + 0.5f) / (float)n + rot.x;
    float b = radical_inverse2((uint)k) + rot.y;
    a -= floor(a);
    b -= floor(b);
    return (float2)(a, b);
}

/* Shirley-Chiu concentric map of [0, 1)^2 onto the unit disk (keeps strata compact). */
static inline float2 concentric_disk(float2 u)
{
    const float a = 2.0f * u.x - 1.0f;
    const float b = 2.0f * u.y - 1.0f;
    if (a == 0.0f && b == 0.0f)
        return (float2)(0.0f, 0.0f);
    float r, phi;
    if (fabs(a) > fabs(b)) {
        r = a;
        phi = (PBGI_PI / 4.0f) * (b / a);
    } else {
        r = b;
        phi = (PBGI_PI / 2.0f) - (PBGI_PI / 4.0f) * (a / b);
    }
    return (float2)(r * cos(phi), r * sin(phi));
}

/* Direction in the cone around unit `axis` with 1 - cos(half angle) = omc, uniform in solid
 * angle, from a disk point (concentric map keeps the strata). */
static inline float3 cone_direction(float3 axis, float omc, float2 d)
{
    float3 t, b;
    pbgi_tangent_frame(axis, &t, &b);
    const float rr = d.x * d.x + d.y * d.y;
    const float ct = 1.0f - rr * omc;
    const float g = sqrt(fmax(omc * (2.0f - rr * omc), 0.0f));
    return normalize(t * (d.x * g) + b * (d.y * g) + axis * ct);
}

/* Cycles' spot cone: smoothstep((cos - cos_half) / ((1 - cos_half) * blend)), a step when
 * blend = 0 (intern/cycles/kernel/light/spot.h, spot_light_attenuation, Cycles 4.x-5.0). `dir` is
 * the unit direction from the light towards the lit point. */
static inline float spot_attenuation(const LightRecord *lt, float3 dir)
{
    const float c = dot(dir, f3(lt->direction));
    if (lt->spot_smooth <= 0.0f)
        return c > lt->spot_cos_half ? 1.0f : 0.0f;
    const float f = (c - lt->spot_cos_half) / lt->spot_smooth;
    if (f <= 0.0f)
        return 0.0f;
    if (f >= 1.0f)
        return 1.0f;
    return f * f * (3.0f - 2.0f * f);
}

/* One edge of Lambert's polygon formula: angle(a, b) * (n . unit(a x b)), a, b relative to the
 * point. atan2 keeps precision for short edges where acos would not. */
static inline float edge_term(float3 a, float3 b, float3 n)
{
    const float3 c = cross(a, b);
    const float len = length(c);
    if (len <= 0.0f)
        return 0.0f;
    return atan2(len, dot(a, b)) * dot(n, c) / len;
}

/* Vertex k of the area light's polygon, relative to the point p. */
static inline float3 area_vertex(const LightRecord *lt, int k, float3 p)
{
    const float3 c = f3(lt->position) - p;
    const float3 u = f3(lt->axis_u);
    const float3 v = f3(lt->axis_v);
    if (lt->kind == PBGI_LIGHT_TRIANGLE) { /* corner 0, the edges to corners 1 and 2 */
        k %= 3;
        return k == 0 ? c : (k == 1 ? c + u : c + v);
    }
    if (lt->kind == PBGI_LIGHT_AREA_RECT) {
        k &= 3;
        const float su = (k == 0 || k == 3) ? -1.0f : 1.0f;
        const float sv = (k < 2) ? -1.0f : 1.0f;
        return c + u * su + v * sv;
    }
    /* Equal-area regular polygon inscribed-and-scaled in the ellipse. */
    const float step = 2.0f * PBGI_PI / (float)AREA_NGON;
    const float scale = sqrt(step / sin(step));
    const float phi = step * (float)(k % AREA_NGON);
    return c + (u * cos(phi) + v * sin(phi)) * scale;
}

/* Solid-angle-like integral sum: 2 E / L of the polygon clipped to n . x >= 0 (Lambert). A
 * convex polygon crosses the plane at most twice: the clipped edges end at the exit point X and
 * start at the entry point Y, and the closing edge X -> Y lies in the tangent plane. */
static inline float polygon_irradiance_factor(const LightRecord *lt, float3 p, float3 n)
{
    const int nv = lt->kind == PBGI_LIGHT_TRIANGLE ? 3
                   : (lt->kind == PBGI_LIGHT_AREA_RECT ? 4 : AREA_NGON);
    float sum = 0.0f;
    float3 ex = (float3)(0.0f), en = (float3)(0.0f);
    int has_ex = 0, has_en = 0;
    float3 a = area_vertex(lt, 0, p);
    float ha = dot(n, a);
    for (int k = 0; k < nv; ++k) {
        const float3 b = area_vertex(lt, k + 1, p);
        const float hb = dot(n, b);
        if (ha >= 0.0f && hb >= 0.0f) {
            sum += edge_term(a, b, n);
        } else if (ha >= 0.0f) {
            ex = a + (b - a) * (ha / (ha - hb));
            has_ex = 1;
            sum += edge_term(a, ex, n);
        } else if (hb >= 0.0f) {
            en = a + (b - a) * (ha / (ha - hb));
            has_en = 1;
            sum += edge_term(en, b, n);
        }
        a = b;
        ha = hb;
    }
    if (has_ex && has_en)
        sum += edge_term(ex, en, n);
    return fabs(sum);
}

static inline float area_of(const LightRecord *lt)
{
    const float a = length(cross(f3(lt->axis_u), f3(lt->axis_v)));
    if (lt->kind == PBGI_LIGHT_TRIANGLE)
        return 0.5f * a;
    return lt->kind == PBGI_LIGHT_AREA_RECT ? 4.0f * a : PBGI_PI * a;
}

/* Sample at unit-disk point d of a point/spot light with radius r seen from the ray origin (vo = center - org,
 * axis = unit vo, (t, b) completing it, omc = 1 - cos of the sphere's half angle). Sphere:
 * a direction uniform in the cone it subtends, weight = receiver cosine. Soft-falloff disk
 * (facing the point): a point uniform on it, weight = cos_r cos_l / t^2. Sets the unit
 * direction *w and the shadow-ray length *tmax. */
static inline float point_light_sample(int sphere, float r, float3 n, float3 vo, float3 axis,
                                       float3 t, float3 b, float omc, float2 d, float3 *w,
                                       float *tmax)
{
    if (sphere) {
        *w = cone_direction(axis, omc, d);
        /* Distance to the near side of the sphere along w. */
        const float tc = dot(vo, *w);
        *tmax = tc - sqrt(fmax(r * r - (dot(vo, vo) - tc * tc), 0.0f));
        return fmax(dot(n, *w), 0.0f);
    }
    const float3 dq = vo + (t * d.x + b * d.y) * r;
    const float t2 = dot(dq, dq);
    const float tinv = rsqrt(t2);
    *w = dq * tinv;
    *tmax = t2 * tinv;
    return fmax(dot(n, *w), 0.0f) * fmax(dot(axis, *w), 0.0f) / t2;
}

/* Fraction of a soft spot's weight (point_light_sample) that its cone lets through:
 * sum(weight x attenuation) / sum(weight) over a fixed polar grid of SPOT_RINGS x SPOT_SECTORS
 * equal-area cells. Exact 1 or 0 when every direction from the light to the point lies inside
 * the full cone or outside the cone (the directions are within asin(r / d) of the center's). The
 * grid is the same for every point, so its small error (< 0.2% on a 0.3 blend) varies smoothly
 * over the surface; a rotated Hammersley set of the same size errs by up to 4% and looks noisy. */
static inline float spot_cone_fraction(const LightRecord *lt, int sphere, float r, float3 n,
                                       float3 vo, float3 axis, float3 t, float3 b, float omc)
{
    const float c0 = clamp(dot(-axis, f3(lt->direction)), -1.0f, 1.0f);
    const float theta = acos(c0);
    const float delta = asin(fmin(r * rsqrt(dot(vo, vo)), 1.0f));
    const float cos_lo = cos(fmin(theta + delta, PBGI_PI));
    const float cos_hi = cos(fmax(theta - delta, 0.0f));
    if (cos_lo > lt->spot_cos_half + lt->spot_smooth)
        return 1.0f;
    if (cos_hi <= lt->spot_cos_half)
        return 0.0f;
    float aw = 0.0f, ww = 0.0f;
    float3 w;
    float tmax;
    for (int i = 0; i < SPOT_RINGS; ++i) {
        const float rho = sqrt(((float)i + 0.5f) / (float)SPOT_RINGS);
        for (int j = 0; j < SPOT_SECTORS; ++j) {
            const float phi = (2.0f * PBGI_PI / (float)SPOT_SECTORS)
                              * ((float)j + 0.5f * (float)(i & 1));
            const float2 d = (float2)(rho * cos(phi), rho * sin(phi));
            const float wgt = point_light_sample(sphere, r, n, vo, axis, t, b, omc, d, &w,
                                                 &tmax);
            ww += wgt;
            aw += wgt * spot_attenuation(lt, -w);
        }
    }
    return ww > 0.0f ? aw / ww : spot_attenuation(lt, -axis);
}

/* E / pi of one light at point p (normal n), shadow rays from org. Returns RGB. */
static float3 light_contribution(const LightRecord *lt, int li, float3 p, float3 n, float3 org,
                                 uint seed, int samples, const __global BvhNode *nodes,
                                 int node_count, const __global float4 *tris,
                                 __global int *error)
{
    const float3 power = f3(lt->power);
    const float2 rot = sample_rotation(seed, li);

    if (lt->kind == PBGI_LIGHT_SUN) {
        const float3 to_sun = -f3(lt->direction);
        const float cosb = dot(n, to_sun);
        if (cosb <= 0.0f)
            return (float3)(0.0f);
        float frac;
        if (lt->sun_half_angle <= 0.0f) {
            frac = bvh_occluded(org, to_sun, PBGI_RAY_FAR, nodes, node_count, tris, error)
                       ? 0.0f : 1.0f;
        } else {
            const float s = sin(0.5f * lt->sun_half_angle);
            const float omc = 2.0f * s * s;
            float num = 0.0f, den = 0.0f;
            for (int k = 0; k < samples; ++k) {
                const float3 w = cone_direction(to_sun, omc,
                                                concentric_disk(sample2(k, samples, rot)));
                const float c = fmax(dot(n, w), 0.0f);
                den += c;
                if (c > 0.0f && !bvh_occluded(org, w, PBGI_RAY_FAR, nodes, node_count, tris,
                                              error))
                    num += c;
            }
            frac = den > 0.0f ? num / den : 1.0f;
        }
        return power * (cosb * frac / PBGI_PI);
    }

    if (lt->kind == PBGI_LIGHT_POINT || lt->kind == PBGI_LIGHT_SPOT) {
        const float3 c = f3(lt->position);
        const float3 v = c - p;
        const float d2 = dot(v, v);
        if (d2 <= 0.0f)
            return (float3)(0.0f);
        const float cosb = dot(n, v) * rsqrt(d2);
        if (cosb <= 0.0f)
            return (float3)(0.0f);
        const int spot = lt->kind == PBGI_LIGHT_SPOT;
        const int sphere = (lt->flags & PBGI_LIGHT_FLAG_SPHERE) != 0;
        const float3 vo = c - org;
        const float do2 = dot(vo, vo);
        const float dist_o = sqrt(do2);
        const float3 axis = vo / dist_o;
        const float r = lt->radius;
        float frac;
        if (r <= 0.0f || (sphere && do2 <= r * r)) {
            /* Hard (or the point is inside the sphere): one ray to the center. The cone is
             * evaluated from the point, not the offset ray origin: a narrow blend is steep. */
            frac = spot ? spot_attenuation(lt, -v * rsqrt(d2)) : 1.0f;
            if (frac > 0.0f && bvh_occluded(org, axis, dist_o, nodes, node_count, tris, error))
                frac = 0.0f;
        } else {
            const float sin2 = r * r / do2;
            const float omc = sin2 / (1.0f + sqrt(1.0f - sin2));
            float3 t, b;
            pbgi_tangent_frame(axis, &t, &b);
            float3 w;
            float tmax;
            /* The spot cone, a smooth factor, is integrated on its own without rays (see
             * spot_cone_fraction), seen from the point itself (not the offset ray origin); the
             * shadow rays then give the visible part of the attenuated weight. 16 shadow
             * samples alone leave ~7% noise across a soft edge. */
            float cone = 1.0f;
            if (spot) {
                const float3 axis_p = v * rsqrt(d2);
                const float sin2_p = fmin(r * r / d2, 1.0f);
                float3 tp, bp;
                pbgi_tangent_frame(axis_p, &tp, &bp);
                cone = spot_cone_fraction(lt, sphere, r, n, v, axis_p, tp, bp,
                                          sin2_p / (1.0f + sqrt(1.0f - sin2_p)));
            }
            float num = 0.0f, den = 0.0f;
            if (cone > 0.0f) {
                for (int k = 0; k < samples; ++k) {
                    float wgt = point_light_sample(
                        sphere, r, n, vo, axis, t, b, omc,
                        concentric_disk(sample2(k, samples, rot)), &w, &tmax);
                    if (spot)
                        wgt *= spot_attenuation(lt, -w);
                    den += wgt;
                    if (wgt > 0.0f
                        && !bvh_occluded(org, w, tmax, nodes, node_count, tris, error))
                        num += wgt;
                }
            }
            frac = cone * (den > 0.0f ? num / den : 1.0f);
        }
        /* E / pi = I cos / d^2 / pi with I = P / (4 pi); the soft-falloff disk of radius r
         * (radiance I / (pi r^2)) gives I cos / (d^2 + r^2) while the disk is above the
         * tangent plane (its irradiance vector points along the axis). */
        const float dd = sphere ? d2 : d2 + r * r;
        return power * (cosb * frac / (4.0f * PBGI_PI * PBGI_PI * dd));
    }

    /* Area lights: rectangle or ellipse, emitting towards `direction` only; or an emissive
     * triangle (corner `position`, edges axis_u, axis_v), from both sides with
     * PBGI_LIGHT_FLAG_TWO_SIDED as Cycles' emission shines. */
    const int triangle = lt->kind == PBGI_LIGHT_TRIANGLE;
    const int two_sided = (lt->flags & PBGI_LIGHT_FLAG_TWO_SIDED) != 0;
    const float3 u = f3(lt->axis_u);
    const float3 v = f3(lt->axis_v);
    const float3 c = triangle ? f3(lt->position) + (u + v) * (1.0f / 3.0f) : f3(lt->position);
    const float3 nl = f3(lt->direction);
    const float3 pc = p - c;
    if (two_sided ? dot(nl, pc) == 0.0f : dot(nl, pc) <= 0.0f)
        return (float3)(0.0f);
    const float area = area_of(lt);
    if (area <= 0.0f)
        return (float3)(0.0f);
    const float d2 = dot(pc, pc);
    const float extent = length(u) + length(v);
    /* E / pi = L * factor, radiance L = P / (pi A); the point form for lights small against
     * their distance, Lambert's clipped polygon otherwise. */
    float factor;
    if (extent * extent < AREA_SMALL * AREA_SMALL * d2) {
        const float cr = fmax(-dot(n, pc), 0.0f) * rsqrt(d2);
        const float cl = fabs(dot(nl, pc)) * rsqrt(d2);
        factor = area * cr * cl / (PBGI_PI * d2);
    } else {
        factor = polygon_irradiance_factor(lt, p, n) / (2.0f * PBGI_PI);
    }
    if (factor <= 0.0f)
        return (float3)(0.0f);
    const int rect = lt->kind == PBGI_LIGHT_AREA_RECT;
    float num = 0.0f, den = 0.0f;
    for (int k = 0; k < samples; ++k) {
        const float2 s = sample2(k, samples, rot);
        float3 q;
        if (triangle) { /* uniform on the triangle */
            const float sq = sqrt(s.x);
            q = f3(lt->position) + u * (sq * (1.0f - s.y)) + v * (sq * s.y);
        } else {
            const float2 q2 = rect ? (float2)(2.0f * s.x - 1.0f, 2.0f * s.y - 1.0f)
                                   : concentric_disk(s);
            q = c + u * q2.x + v * q2.y;
        }
        const float3 dq = q - org;
        const float r2 = dot(dq, dq);
        if (r2 <= 0.0f)
            continue;
        const float rinv = rsqrt(r2);
        const float3 w = dq * rinv;
        const float wgt = fmax(dot(n, w), 0.0f)
                          * (two_sided ? fabs(dot(nl, w)) : fmax(-dot(nl, w), 0.0f)) / r2;
        den += wgt;
        /* An emissive triangle is in the BVH itself: the ray stops just short of it. */
        const float tmax = triangle ? r2 * rinv * (1.0f - EMITTER_RAY_SHORT) : r2 * rinv;
        if (wgt > 0.0f && !bvh_occluded(org, w, tmax, nodes, node_count, tris, error))
            num += wgt;
    }
    const float frac = den > 0.0f ? num / den : 1.0f;
    return power * (factor * frac / (PBGI_PI * area));
}

/* Ray k of `samples` cosine-distributed about n (frame t, b), the set rotated by rot: the
 * sample set the world's light and the enclosure and contact rays share. */
static inline float3 cosine_direction(float3 n, float3 t, float3 b, int k, int samples,
                                      float2 rot)
{
    const float2 d = concentric_disk(sample2(k, samples, rot));
    const float z = sqrt(fmax(1.0f - d.x * d.x - d.y * d.y, 0.0f));
    return normalize(t * d.x + b * d.y + n * z);
}

/* World: constant radiance times the escaping fraction of cosine-distributed rays. */
static float world_visibility(float3 n, float3 org, uint seed, int salt, int samples,
                              const __global BvhNode *nodes, int node_count,
                              const __global float4 *tris, __global int *error)
{
    const float2 rot = sample_rotation(seed, salt);
    float3 t, b;
    pbgi_tangent_frame(n, &t, &b);
    int open = 0;
    for (int k = 0; k < samples; ++k) {
        const float3 w = cosine_direction(n, t, b, k, samples, rot);
        if (!bvh_occluded(org, w, PBGI_RAY_FAR, nodes, node_count, tris, error))
            ++open;
    }
    return (float)open / (float)samples;
}

/* Shadow-ray origin: p moved along n by ray_eps (from the scene's size) plus a few float32
 * ulps of p's own largest coordinate (direct.py shadow_epsilon, ray_origins). */
static inline float3 ray_origin(float3 p, float3 n, float ray_eps)
{
    return p + n * (ray_eps + PBGI_ULP_EPS * fmax(fabs(p.x), fmax(fabs(p.y), fabs(p.z))));
}

/* One work-item per point i in [point_begin, point_end); arrays are packed float3 (N, 3). */
__kernel void direct_light(const int point_begin, const int point_end,
                           __global const float *position, __global const float *normal,
                           __global const BvhNode *nodes, const int node_count,
                           __global const float4 *tris,
                           __global const LightRecord *lights, const int light_count,
                           const float world_r, const float world_g, const float world_b,
                           const float ray_eps, const int light_samples,
                           const int world_samples, __global float *out,
                           __global int *error)
{
    const int i = point_begin + (int)get_global_id(0);
    if (i >= point_end)
        return;
    const float3 p = vload3(i, position);
    const float3 n = normalize(vload3(i, normal));
    const float3 org = ray_origin(p, n, ray_eps);
    /* A surface facing against the point within the rays' offset of it (a box's bottom face
     * resting on a one-sided ground plane, or that plane under it) covers the point: Cycles'
     * rays from it meet that surface at once, while rays from the offset origin would start
     * beyond it (and see the sky under the ground). The point's own face is met from behind. */
    const float3 gap = org - p;
    if (bvh_front_hit(p - gap, gap, 2.0f, nodes, node_count, tris, error)) {
        vstore3((float3)(0.0f), i, out);
        return;
    }
    const uint seed = point_seed(p);
    float3 sum = (float3)(0.0f);
    for (int li = 0; li < light_count; ++li) {
        const LightRecord lt = lights[li];
        sum += light_contribution(&lt, li, p, n, org, seed, light_samples, nodes, node_count,
                                  tris, error);
    }
    const float3 world = (float3)(world_r, world_g, world_b);
    if (world_r > 0.0f || world_g > 0.0f || world_b > 0.0f)
        sum += world * world_visibility(n, org, seed, light_count, world_samples, nodes,
                                        node_count, tris, error);
    vstore3(sum, i, out);
}

/* Point i's unit normal n, its frame (t, b), ray origin and the rotation of the world's sample
 * set (salt -1) that the enclosure and contact kernels cast from it (`cosine_direction`). */
static inline void cosine_rays_at(int i, __global const float *position,
                                  __global const float *normal, float ray_eps, float3 *n,
                                  float3 *t, float3 *b, float3 *org, float2 *rot)
{
    const float3 p = vload3(i, position);
    *n = normalize(vload3(i, normal));
    *org = ray_origin(p, *n, ray_eps);
    *rot = sample_rotation(point_seed(p), -1);
    pbgi_tangent_frame(*n, t, b);
}

/* Fraction of cosine-distributed rays (the world's sample set, salt -1) whose first hit is the
 * back of a surface: 1 for a point enclosed by a closed object (under a box standing on it),
 * 0 in the open. The gather uses it to silence receivers that cannot see any light. Once
 * `max_open` rays have met no back face the point is known to be open enough; it stops and
 * writes 0 (most points stop after a few rays). `near` > 0: a ray that meets any surface
 * closer than `near` counts as blocked too; back faces count only closer than `far`, and
 * not at all when `far` <= `near` (the near test has found them; contact.py). */
__kernel void back_face_fraction(const int point_begin, const int point_end,
                                 __global const float *position, __global const float *normal,
                                 __global const BvhNode *nodes, const int node_count,
                                 __global const float4 *tris, const float ray_eps,
                                 const int samples, const int max_open,
                                 const int emitters_two_sided, const float near,
                                 const float far, __global float *out,
                                 __global int *error)
{
    const int i = point_begin + (int)get_global_id(0);
    if (i >= point_end)
        return;
    float3 n, t, b, org;
    float2 rot;
    cosine_rays_at(i, position, normal, ray_eps, &n, &t, &b, &org, &rot);
    int back = 0, open = 0;
    for (int k = 0; k < samples && open < max_open; ++k) {
        const float3 w = cosine_direction(n, t, b, k, samples, rot);
        if ((near > 0.0f && bvh_occluded(org, w, near, nodes, node_count, tris, error))
            || (far > near && bvh_first_facing(org, w, far, emitters_two_sided, nodes,
                                               node_count, tris, error) < 0))
            ++back;
        else
            ++open;
    }
    out[i] = open >= max_open ? 0.0f : (float)back / (float)samples;
}

/* The nearest surface met on its front by `samples` cosine-distributed rays (the world's sample
 * set) within `reach`: its triangle in tree order, or -1 (as the float's bits: out is float),
 * and the distance. contact_light.py finds with it the surface a corner's vertex stands on. */
__kernel void touching_triangle(const int point_begin, const int point_end,
                                __global const float *position, __global const float *normal,
                                __global const BvhNode *nodes, const int node_count,
                                __global const float4 *tris, const float ray_eps,
                                const int samples, const float reach, __global float *out,
                                __global int *error)
{
    const int i = point_begin + (int)get_global_id(0);
    if (i >= point_end)
        return;
    float3 n, t, b, org;
    float2 rot;
    cosine_rays_at(i, position, normal, ray_eps, &n, &t, &b, &org, &rot);
    int best_tri = -1;
    float best = reach;
    for (int k = 0; k < samples; ++k) {
        const float3 w = cosine_direction(n, t, b, k, samples, rot);
        float hit_t;
        const int tri = bvh_closest_front(org, w, best, nodes, node_count, tris, error, &hit_t);
        if (tri >= 0 && hit_t < best) {
            best = hit_t;
            best_tri = tri;
        }
    }
    out[2 * i] = as_float(best_tri);
    out[2 * i + 1] = best;
}

/* Whether some triangle (either side) blocks the segment from position[i] to end[i]
 * (0 < t < 1 along it): 1.0 or 0.0. occluded_clusters.py asks it whether the two halves of a
 * flat cluster see each other along its plane (a wall standing on a floor between them). */
__kernel void segment_blocked(const int point_begin, const int point_end,
                              __global const float *position, __global const float *end,
                              __global const BvhNode *nodes, const int node_count,
                              __global const float4 *tris, const float ray_eps,
                              __global float *out, __global int *error)
{
    const int i = point_begin + (int)get_global_id(0);
    if (i >= point_end)
        return;
    (void)ray_eps;
    const float3 org = vload3(i, position);
    out[i] = bvh_occluded(org, vload3(i, end) - org, 1.0f, nodes, node_count, tris, error)
                 ? 1.0f : 0.0f;
}

/* Record layout, for the host's check against LIGHT_RECORD_DTYPE: sizeof, then offsets. */
__kernel void direct_light_layout(__global int *out)
{
    LightRecord r;
    const __private char *base = (const __private char *)&r;
    out[0] = (int)sizeof(LightRecord);
    out[1] = (int)((const __private char *)&r.position - base);
    out[2] = (int)((const __private char *)&r.kind - base);
    out[3] = (int)((const __private char *)&r.direction - base);
    out[4] = (int)((const __private char *)&r.radius - base);
    out[5] = (int)((const __private char *)&r.axis_u - base);
    out[6] = (int)((const __private char *)&r.spot_cos_half - base);
    out[7] = (int)((const __private char *)&r.axis_v - base);
    out[8] = (int)((const __private char *)&r.spot_smooth - base);
    out[9] = (int)((const __private char *)&r.power - base);
    out[10] = (int)((const __private char *)&r.sun_half_angle - base);
    out[11] = (int)((const __private char *)&r.flags - base);
}
