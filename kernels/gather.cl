/* Point-based gather: one work-item per receiver, stack traversal of the cluster tree into
 * the receiver's raster cube (raster.h), then the cosine-weighted integral.
 *
 * Per node: cull it if its box lies below the receiver's tangent plane; if the receiver is
 * outside the node's bounding sphere and the node's solid angle A(w) / r^2 (two-sided projected
 * area toward the receiver: back faces emit nothing but still occlude) is below
 * max_solid_angle, splat it as one square of color P(w) / A(w); else open it (children, or a
 * leaf's surfels; back-facing surfels are drawn black). Surfels closer than NEAR_RADII
 * radii, or covering more than NEAR_OMEGA sr, are drawn exactly (a ray per subpixel against the
 * triangle piece the surfel stands for, or its disk when it merges several triangles) so
 * corners do not leak; the others are squares too. Result: E / pi per receiver.
 * max_distance (a kernel argument, INFINITY but for the AO bake) drops what lies farther; built
 * with PBGI_OCCLUSION the result is instead the cosine-weighted fraction of the hemisphere that
 * nothing covers (raster.h), Cycles' AO.
 * addon/core/gather_reference.py is the numpy twin.
 *
 * Two traversals share the per-node test (node_test) and the drawing:
 * - gather: a private stack per work-item over the node array in global memory (or per part
 *   of a receiver's cube: CUBE_PARTS, raster.h).
 * - gather_chunked_local: the paper's chunking (docs/design.md section 6) with the chunk in __local memory.
 *   Nodes are laid out in chunks (addon/core/chunks.py) whose children come after their
 *   parents. A work-group sweeps the chunks in order, loading only the next chunk that one of
 *   its receivers has a pending node in (chunks nobody needs are skipped); each receiver
 *   traverses inside the loaded chunk and defers nodes of later chunks to its pending list.
 * With PBGI_COUNTERS, per receiver: nodes visited, far (cluster) splats, mid (surfel square)
 * splats, near (exact disk) splats, chunks loaded by its work-group, and the number of bits set
 * in its work-group's 65536-bit map of visited nodes (node index mod 65536; the host turns it
 * into the union of visited nodes, exact below 65536 nodes, a linear-counting estimate above).
 */
#include "records.h"
#include "frame.h"
#include "sh.h"
#include "raster.h"

/* The rule constants below come from addon/core/gather_rules.py, their one home (the numpy
 * twin uses the same): every build passes them as -D options. */
#if !defined(NEAR_RADII) || !defined(SLIVER_REACH) || !defined(FLAT_CLUSTER) || \
    !defined(BACK_FACING_SHARE) || !defined(SPHERE_FACTOR) || !defined(CONTACT_COS) || \
    !defined(CLUTTERED_SPHERE_FACTOR) || \
    !defined(CONTACT_REACH) || !defined(OPEN_BEHIND) || !defined(SOLID_ANGLE_CORRECTION) || \
    !defined(OWN_CONVEX_COS) || !defined(OWN_CONVEX_REACH) || !defined(OWN_CONVEX_DEPTH) || \
    !defined(OWN_PLANE)
#error "gather.cl: NEAR_RADII, SLIVER_REACH, FLAT_CLUSTER, BACK_FACING_SHARE, *SPHERE_FACTOR, CONTACT_*, OPEN_BEHIND, SOLID_ANGLE_CORRECTION, OWN_CONVEX_*, OWN_PLANE: gather_rules.py"
#endif
#ifndef STACK_SIZE
#define STACK_SIZE 64
#endif
#ifndef NEAR_OMEGA
#define NEAR_OMEGA (2.0f * PIX_D * PIX_D)
#endif
#ifndef PBGI_CONTACT
#define PBGI_CONTACT PBGI_OCCLUSION /* the contact rule below (for light too it measured worse) */
#endif

#ifndef PBGI_COMPLETENESS
#define PBGI_COMPLETENESS 0
#endif

#ifndef PBGI_COUNTERS
#define PBGI_COUNTERS 0
#endif
#define COUNTERS PBGI_COUNTERS_COUNT
#define UNION_WORDS PBGI_UNION_WORDS /* visited-node map per work-group (counters; records.py) */
#ifndef CHUNK_ORDER_SWEEP
#define CHUNK_ORDER_SWEEP 0
#endif

#define ERROR_STACK_OVERFLOW PBGI_ERROR_STACK_OVERFLOW
#define ERROR_PENDING_OVERFLOW PBGI_ERROR_PENDING_OVERFLOW

/* Draws one surfel; returns 1 for a square splat, 2 for an exact disk, 0 for nothing. */
inline int draw_surfel(RASTER_SPACE raster_cube *rc, __global const pbgi_surfel *s, float3 radiance,
                       float3 x, float3 T, float3 B, float3 N, float2 limits,
                       __constant const float *pixel_solid_angle)
{
    float3 p = vload3(0, s->position);
    float3 n = vload3(0, s->normal);
    float r = s->radius;
    float3 c = p - x;
    float d2 = dot(c, c);
#if PBGI_CONTACT
    /* Contact (AO): a receiver less than limits.y behind a surface that faces against it,
     * within its disk (a box's bottom face on the floor), sees nothing: Cycles' AO rays
     * starting on such a face hit the other surface at once. */
    float depth = dot(n, c); /* how far the receiver is behind the surfel's plane */
    if (dot(n, N) < -CONTACT_COS && depth >= 0.0f && depth < limits.y
            && d2 - depth * depth < CONTACT_REACH * CONTACT_REACH * r * r) {
        raster_cover_all(rc);
        return 2;
    }
#endif
    if (d2 <= 0.0f || d2 > limits.x * limits.x)
        return 0;
    float d = sqrt(d2);
    float cos_emit = -dot(n, c) / d;
    const bool facing = cos_emit >= 0.0f;
    float nn = dot(n, N);
    if (!facing) { /* back-facing: sends nothing this way, but hides what is behind */
        if (s->flags & PBGI_SURFEL_TWO_SIDED)
            return 0; /* its backward twin draws this side */
        /* On a convex surface a neighbor's tangent disk passes over the receiver: within
         * OWN_CONVEX_REACH radii of its center, no more behind its plane than the surface
         * bending from the surfel's normal to the receiver's puts it (lateral distance x
         * sine of the angle, twice the sag) plus a facet's sag (OWN_CONVEX_DEPTH radii: the
         * mesh's flat triangles under smooth normals), the receiver is on that surface,
         * outside it, and the disk hides nothing. */
        float depth = -cos_emit * d, lateral2 = fmax(0.0f, d2 - depth * depth);
        if (nn >= OWN_CONVEX_COS && lateral2 <= OWN_CONVEX_REACH * OWN_CONVEX_REACH * r * r
                && depth <= sqrt(lateral2 * fmax(0.0f, 1.0f - nn * nn)) + OWN_CONVEX_DEPTH * r)
            return 0;
        cos_emit = -cos_emit;
        radiance = (float3)(0.0f);
    }
#if OWN_PLANE
    else if (nn >= OWN_CONVEX_COS && -dot(n, c) <= OWN_CONVEX_DEPTH * r
             && d2 <= DISK_SPREAD * DISK_SPREAD * r * r) {
        /* The receiver lies on the disk (a neighbor on its own smooth surface, no farther in
         * front of its plane than a facet's sag): seen from there it shows only its edge, but
         * the exact rays meet it at t ~ 0 on either side as float rounding goes, and the
         * whole hemisphere took its light (a lone texel of the torus 7x its neighbors). */
        return 0;
    }
#endif
    if (dot(N, c) + r * sqrt(fmax(0.0f, 1.0f - nn * nn)) <= 0.0f)
        return 0; /* entirely below the tangent plane */
    float omega = s->area * cos_emit / d2;
    float3 cl = (float3)(dot(c, T), dot(c, B), dot(c, N));
    bool near = d < NEAR_RADII * r || omega > NEAR_OMEGA;
    if (!near && (s->flags & PBGI_SURFEL_TRIANGLE) && d < NEAR_RADII * SLIVER_REACH * r) {
        /* A sliver reaches far past its disk: drawn exactly while its reach spans a pixel
         * (as a square at its centroid it left the fan's center of a disk empty). */
        float3 v0 = vload3(0, s->v0), e1 = vload3(0, s->e1), e2 = vload3(0, s->e2);
        float reach2 = fmax(dot(v0 - p, v0 - p), fmax(dot(v0 + e1 - p, v0 + e1 - p),
                                                       dot(v0 + e2 - p, v0 + e2 - p)));
        float reach = sqrt(reach2);
        near = reach > 2.0f * r && d * PIX_D < reach;
    }
    if (near) {
        if (s->flags & PBGI_SURFEL_TRIANGLE) {
            float3 a = vload3(0, s->v0) - x, e1 = vload3(0, s->e1), e2 = vload3(0, s->e2);
            splat_exact(rc, true, (float3)(dot(a, T), dot(a, B), dot(a, N)),
                        (float3)(dot(e1, T), dot(e1, B), dot(e1, N)),
                        (float3)(dot(e2, T), dot(e2, B), dot(e2, N)), 0.0f, radiance, facing,
                        pixel_solid_angle + NPIX);
        } else {
            float3 nl = (float3)(dot(n, T), dot(n, B), dot(n, N));
            splat_exact(rc, false, cl, nl, nl, r, radiance, facing, pixel_solid_angle + NPIX);
        }
        return 2;
    }
    if (cl.z > 0.0f) {
        float3 nl = (float3)(dot(n, T), dot(n, B), dot(n, N));
        float4 plane = oriented_plane(n, dot(n, c));
        float3 box_he = r * sqrt(fmax((float3)(0.0f), (float3)(1.0f) - n * n));
        splat_square(rc, cl / d, omega, radiance, d,
                     r * sqrt(fmax(0.0f, 1.0f - cos_emit * cos_emit)), nl, r, plane, c, box_he,
                     facing, pixel_solid_angle);
        return 1;
    }
    return 0;
}

#define NODE_SKIP 0
#define NODE_SPLAT 1
#define NODE_OPEN 2

/* What to do with a node seen from x: skip it (below the tangent plane, or edge-on), splat it
 * (small enough: fills *w, y, *area, *omega, *dist), or open it. The node is a private copy,
 * so every traversal (global, __local, __constant node storage) shares this test. */
inline int node_test(const pbgi_node *nd, float3 x, float3 N, float max_solid_angle,
                     float2 limits, float3 *w, float *y, float *area, float *omega,
                     float *dist, float3 *he)
{
    const float max_distance = limits.x;
    float3 lo = vload3(0, nd->lo), hi = vload3(0, nd->hi);
    float3 bc = 0.5f * (lo + hi);
    *he = 0.5f * (hi - lo);
#if !PBGI_COMPLETENESS
    /* Below the tangent plane (the AO bake keeps what touches the receiver's own plane from
     * behind, limits.y deep: the floor under a box's bottom face). */
    if (dot(N, bc - x) + dot(fabs(N), *he) <= -limits.y)
        return NODE_SKIP;
#endif
    /* Occluders count within max_distance only (the AO bake; INFINITY otherwise): a box
     * entirely farther is skipped, one that straddles the distance is opened, not splatted. */
    float3 q = fabs(x - bc);
    float3 gap = fmax(q - *he, 0.0f);
    if (dot(gap, gap) > max_distance * max_distance)
        return NODE_SKIP;
    float3 far = q + *he;
    bool straddles = dot(far, far) > max_distance * max_distance;
    bool inside = all(x >= lo) && all(x <= hi);
    float3 dv = vload3(0, nd->center) - x;
    float dist2 = dot(dv, dv);
    if (inside || dist2 <= dot(*he, *he))
        return NODE_OPEN;
    *dist = sqrt(dist2);
    *w = -dv / *dist;
    sh_basis(*w, y);
    *area = sh_eval_two_sided(y, nd->sh_area, vload3(0, nd->area_vector), *w);
#if PBGI_COMPLETENESS
    *area = fmax(*area, 1e-30f);
#endif
    if (*area <= 0.0f)
        return NODE_SKIP; /* edge-on: it neither shines nor hides anything */
    *omega = *area / dist2;
    /* The bounding sphere must be small too: a thin node that mixes surfaces at different
     * depths has a small projected area but must not become one splat. */
    float sphere = M_PI_F * dot(*he, *he) / dist2;
    /* Objects standing on it (NODE_CLUTTERED): one splat would show the floor they hide. */
    const float sphere_factor = nd->flags & PBGI_NODE_CLUTTERED ? CLUTTERED_SPHERE_FACTOR
                                                                : SPHERE_FACTOR;
    /* An occluder separates its parts (occluded_clusters.py): never one splat (but skipped
     * edge-on above, as its parts would be). */
    if (*omega < max_solid_angle && sphere < sphere_factor * max_solid_angle
            && !(nd->flags & PBGI_NODE_SEPARATED)) {
        if (straddles) { /* AO: the share of the box's depth range within the distance */
            float near = sqrt(dot(gap, gap)), span = length(far) - near;
            *omega *= span > 0.0f ? clamp((max_distance - near) / span, 0.0f, 1.0f) : 1.0f;
        }
        return NODE_SPLAT;
    }
    return NODE_OPEN;
}

/* OPEN_BEHIND (gather_rules.py): a node accepted as one splat is checked against the plane of
 * the front layer in the pixel it lands in, where that layer fills the pixel. Centered behind
 * the plane but not wholly behind it, it is opened instead: most of it is hidden (a ceiling
 * cluster reaching past the wall that hides its far part, from the dark room into the lit
 * one), and splatted whole its light would count in full. Wholly behind it, it is splatted:
 * raster_add hides it pixel by pixel (skipped here, it also went missing from the pixels
 * around where nothing hides it: hard_combined_b8 3.86% -> 3.95%). */
inline int open_if_behind(const RASTER_SPACE raster_cube *rc, int what, const pbgi_node *nd,
                          float3 w, float3 he, float3 x, float3 T, float3 B, float3 N)
{
#if OPEN_BEHIND && !PBGI_COMPLETENESS
    if (what == NODE_SPLAT) {
        const float3 u = (float3)(-dot(w, T), -dot(w, B), -dot(w, N));
        if (u.z > 0.0f) {
            const float3 box_c = 0.5f * (vload3(0, nd->lo) + vload3(0, nd->hi)) - x;
            const int behind = raster_behind_front(rc, u, box_c, he);
            return behind == 1 ? NODE_OPEN : NODE_SPLAT;
        }
    }
#endif
    return what;
}

inline void node_splat(RASTER_SPACE raster_cube *rc,
                       const float *power, const float *y, float3 w, float area,
                       float omega, float dist, float3 he, float3 T, float3 B, float3 N,
                       const float *nd_area_vector, float total_area, float3 box_c,
                       bool facing, __constant const float *pixel_solid_angle)
{
    /* Per channel: 9 SH coefficients of power, then its power vector (records.h). */
#if CUBE_RGB
    const float *r = power, *g = power + PBGI_POWER_TERMS, *b = power + 2 * PBGI_POWER_TERMS;
    float3 pc = (float3)(sh_eval_lobe(y, r, vload3(0, r + 9), w),
                         sh_eval_lobe(y, g, vload3(0, g + 9), w),
                         sh_eval_lobe(y, b, vload3(0, b + 9), w));
#else
    const float3 pc = (float3)(0.0f); /* AO: the cube keeps no colors */
#endif
    float3 u = (float3)(-dot(w, T), -dot(w, B), -dot(w, N));
    /* A flat cluster (its area vector as long as its area) is drawn on its plane. */
    float3 v = vload3(0, nd_area_vector);
    float vl = length(v);
    float3 pn = (float3)(0.0f);
    float4 plane = (float4)(0.0f);
    if (vl >= FLAT_CLUSTER * total_area) {
        float3 n = v / vl;
        pn = (float3)(dot(n, T), dot(n, B), dot(n, N));
        plane = oriented_plane(n, -dist * dot(n, w)); /* the area center -w dist is on it */
#if SOLID_ANGLE_CORRECTION
        /* area / dist^2 is the solid angle of a point at the area center; over a flat
         * cluster cos / r^2 varies, and its mean differs at second order in the surfels'
         * spread C (taken uniform over the box, projected onto the plane): the factor
         * 1 + (15 w^T C w - 3 tr C) / (2 d^2), w the direction to the receiver (a square
         * of side L seen head-on: 1 - L^2 / 4 d^2, as the exact solid angle; edge-on more).
         * Without it every gather lost about 1% of a uniform closed field (docs/design.md
         * section 4, SOLID_ANGLE_CORRECTION in gather_rules.py). */
        const float3 c = he * he * (1.0f / 3.0f); /* diagonal spread */
        const float3 pw = w - dot(w, n) * n;      /* P w, P = I - n n^T */
        const float tr = c.x + c.y + c.z - dot(n * n, c); /* tr(P C P) */
        const float ratio = 1.0f + (15.0f * dot(pw * pw, c) - 3.0f * tr) / (2.0f * dist * dist);
        omega *= clamp(ratio, 0.5f, 1.5f);
#endif
    }
    if (u.z > 0.0f)
        splat_square(rc, u, omega, fmax(pc, 0.0f) / area, dist, dot(fabs(w), he), pn,
                     length(he), plane, box_c, he, facing, pixel_solid_angle);
}

/* A node accepted as one splat, shared by both traversals (power: the node's terms, copied
 * from wherever the traversal keeps them); in test mode its area is counted instead. */
inline void splat_counted(RASTER_SPACE raster_cube *rc, const pbgi_node *nd, const float *power,
                          const float *y, float3 w, float area, float omega, float dist,
                          float3 he, float3 T, float3 B, float3 N,
                          __constant const float *pixel_solid_angle, int *counters,
                          float *completeness)
{
#if PBGI_COMPLETENESS
    *completeness += nd->sh_area[0] / (M_PI_F * 0.28209479177387814f);
#else
    /* The box center relative to the receiver: the area center is at -w dist. */
    float3 box_c = 0.5f * (vload3(0, nd->lo) + vload3(0, nd->hi)) - vload3(0, nd->center)
                   - w * dist;
    /* Back-facing (raster.h): its one-sided area toward the receiver is a sliver of the
     * two-sided one. */
    const bool facing = sh_eval_lobe(y, nd->sh_area, vload3(0, nd->area_vector), w)
                        > BACK_FACING_SHARE * area;
    node_splat(rc, power, y, w, area, omega, dist, he, T, B, N, nd->area_vector,
               nd->sh_area[0] * (1.0f / (M_PI_F * 0.28209479177387814f)), box_c, facing,
               pixel_solid_angle);
#if PBGI_COUNTERS
    counters[1] += 1;
#endif
#endif
}

/* The surfels of a leaf; counts square and disk splats. */
inline void draw_leaf(RASTER_SPACE raster_cube *rc,
                      const pbgi_node *nd, __global const pbgi_surfel *surfels,
                      __global const float *surfel_radiance, float3 x, float3 T, float3 B,
                      float3 N, float2 limits, __constant const float *pixel_solid_angle,
                      int *counters, float *completeness)
{
    int end = nd->surfel_begin + nd->surfel_count;
    for (int s = nd->surfel_begin; s < end; ++s) {
#if PBGI_COMPLETENESS
        *completeness += surfels[s].area;
#else
#if CUBE_RGB
        const float3 radiance = vload3(s, surfel_radiance);
#else
        const float3 radiance = (float3)(0.0f);
#endif
        int kind = draw_surfel(rc, surfels + s, radiance, x, T, B, N, limits, pixel_solid_angle);
#if PBGI_COUNTERS
        if (kind)
            counters[kind == 1 ? 2 : 3] += 1;
#endif
#endif
    }
}

/* Receiver r's offset position and tangent frame. receiver_normal holds two unit vectors per
 * receiver: the shading normal N (row 2r) and the geometric normal of its face (row 2r + 1),
 * returned as *G in the local frame (T, B, N) for raster_integrate. */
inline void receiver_frame(int r, __global const float *receiver_position,
                           __global const float *receiver_normal, float offset, float3 *x,
                           float3 *T, float3 *B, float3 *N, float3 *G)
{
    *N = normalize(vload3(2 * r, receiver_normal));
    *x = vload3(r, receiver_position) + offset * *N;
    pbgi_tangent_frame(*N, T, B);
    float3 g = vload3(2 * r + 1, receiver_normal);
    *G = (float3)(dot(g, *T), dot(g, *B), dot(g, *N));
}

inline void finish_receiver(const RASTER_SPACE raster_cube *rc,
                            float completeness, const int *counters, float3 G,
                            int gid, __constant const float *pixel_weight, __global float *out,
                            __global int *counters_out)
{
#if PBGI_COUNTERS
    for (int k = 0; k < COUNTERS; ++k)
        counters_out[COUNTERS * gid + k] = counters[k];
#endif
#if PBGI_COMPLETENESS
    /* Test mode: the total area of everything the traversal reached, culling off; it must be
     * the total surfel area at every receiver (each surfel counted exactly once). */
    vstore3((float3)(completeness), gid, out);
#else
    vstore3(raster_integrate(rc, pixel_weight, G) * M_1_PI_F, gid, out);
#endif
}


#define GATHER_ARGS                                                                           \
    const int first, const int count,                                                          \
    __global const float *receiver_position, /* 3 * R */                                       \
    __global const float *receiver_normal,   /* 6 * R: shading, geometric normal */            \
    __global const pbgi_node *nodes,                                                           \
    __global const float *node_power,        /* K * 3 * PBGI_POWER_TERMS */                    \
    __global const pbgi_surfel *surfels,     /* tree order */                                  \
    __global const float *surfel_radiance,   /* 3 * S, tree order */                           \
    __constant const float *pixel_weight,    /* 5 * NPIX: cos-weighted, sr, directions */      \
    const float max_solid_angle, const float offset,                                           \
    const float max_distance,                /* occluders beyond it ignored (AO); or INF */    \
    __global float *out,                     /* 3 * count: E / pi */                           \
    __global int *counters_out,              /* COUNTERS * count, with PBGI_COUNTERS */        \
    __global int *error

#define POWER_FLOATS (3 * PBGI_POWER_TERMS)

#if PBGI_COUNTERS
#define UNION_BEGIN()                                                                          \
    __local uint visited_bits[UNION_WORDS];                                                    \
    for (int i = get_local_id(0); i < UNION_WORDS; i += get_local_size(0))                     \
        visited_bits[i] = 0u;                                                                  \
    barrier(CLK_LOCAL_MEM_FENCE)
#define UNION_VISIT(ni)                                                                        \
    do {                                                                                       \
        counters[0] += 1;                                                                      \
        atomic_or(&visited_bits[((ni) & 0xFFFF) >> 5], 1u << ((ni) & 31));                     \
    } while (0)
#define UNION_END()                                                                            \
    barrier(CLK_LOCAL_MEM_FENCE);                                                              \
    for (int i = 0; i < UNION_WORDS; ++i)                                                      \
        counters[5] += popcount(visited_bits[i])
#else
#define UNION_BEGIN()
#define UNION_VISIT(ni)
#define UNION_END()
#endif

#ifndef CONSTANT_CHUNKS /* that build draws into __global cubes (RASTER_SPACE) */
/* With CUBE_PARTS > 1 (raster.h) work-item gid draws part gid % CUBE_PARTS of receiver
 * gid / CUBE_PARTS: out and counters_out then hold one row per part (the host sums the light;
 * every part counts the same nodes and splats, and part 0 alone the completeness test's area). */
__kernel void gather(GATHER_ARGS)
{
    int gid = get_global_id(0);
    const int receiver = gid / CUBE_PARTS;
    bool active = receiver < count;
    float3 x = (float3)(0.0f), T = x, B = x, N = (float3)(0.0f, 0.0f, 1.0f), G = N;
    if (active)
        receiver_frame(first + receiver, receiver_position, receiver_normal, offset, &x, &T, &B,
                       &N, &G);
    raster_cube rc;
#if CUBE_PARTS > 1
    rc.first = (gid % CUBE_PARTS) * PART_PIX;
#endif
    raster_clear(&rc);
    int counters[COUNTERS] = {0, 0, 0, 0, 0, 0};
    float completeness = 0.0f;
    UNION_BEGIN();
    const float2 limits = (float2)(max_distance, PBGI_CONTACT ? 2.0f * offset : 0.0f);

    int stack[STACK_SIZE];
    int sp = 0;
    if (active)
        stack[sp++] = 0;
    while (sp > 0) {
        int ni = stack[--sp];
        pbgi_node nd = nodes[ni];
        UNION_VISIT(ni);
        float3 w, he;
        float y[PBGI_SH_COEFFS], area, omega, dist;
        int what = node_test(&nd, x, N, max_solid_angle, limits, &w, y, &area, &omega,
                             &dist, &he);
        what = open_if_behind(&rc, what, &nd, w, he, x, T, B, N);
        if (what == NODE_SKIP)
            continue;
        if (what == NODE_SPLAT) {
            float power[POWER_FLOATS];
#if CUBE_RGB
            for (int k = 0; k < POWER_FLOATS; ++k)
                power[k] = node_power[POWER_FLOATS * ni + k];
#endif
            splat_counted(&rc, &nd, power, y, w, area, omega, dist, he, T, B, N,
                          pixel_weight + NPIX, counters, &completeness);
            continue;
        }
        if (nd.first_child >= 0) {
            if (sp + 2 > STACK_SIZE) {
                atomic_or(error, ERROR_STACK_OVERFLOW);
                break;
            }
            stack[sp++] = nd.first_child + 1;
            stack[sp++] = nd.first_child;
            continue;
        }
        draw_leaf(&rc, &nd, surfels, surfel_radiance, x, T, B, N, limits,
                  pixel_weight + NPIX, counters,
                  &completeness);
    }
    UNION_END();
#if PBGI_COMPLETENESS && CUBE_PARTS > 1
    if (gid % CUBE_PARTS)
        completeness = 0.0f;
#endif
    if (active)
        finish_receiver(&rc, completeness, counters, G, gid, pixel_weight, out, counters_out);
}

#endif

#ifdef CHUNK_MAX
/* The paper's chunked traversal with each chunk in __local memory (see the header). */
__kernel void gather_chunked_local(GATHER_ARGS,
                                   __global const int *node_chunk,  /* K: chunk of each node */
                                   __global const int *chunk_begin) /* C + 1: node ranges */
{
    __local pbgi_node chunk_nodes[CHUNK_MAX];
    __local float chunk_power[CHUNK_MAX * POWER_FLOATS];
    __local int group_next;

    int gid = get_global_id(0);
    int lid = get_local_id(0);
    int lsize = get_local_size(0);
    bool active = gid < count;
    float3 x = (float3)(0.0f), T = x, B = x, N = (float3)(0.0f, 0.0f, 1.0f), G = N;
    if (active)
        receiver_frame(first + gid, receiver_position, receiver_normal, offset, &x, &T, &B, &N,
                       &G);
    raster_cube rc;
    raster_clear(&rc);
    int counters[COUNTERS] = {0, 0, 0, 0, 0, 0};
    float completeness = 0.0f;
    UNION_BEGIN();
    const float2 limits = (float2)(max_distance, PBGI_CONTACT ? 2.0f * offset : 0.0f);

    int pending[PENDING_SIZE];
    int npend = 0;
    if (active)
        pending[npend++] = 0;
    for (;;) {
#if CHUNK_ORDER_SWEEP
        /* One sweep in chunk order: each chunk is loaded at most once, but the pending lists
         * hold a breadth-first frontier. */
        int mine = INT_MAX;
        for (int i = 0; i < npend; ++i)
            mine = min(mine, node_chunk[pending[i]]);
        if (lid == 0)
            group_next = INT_MAX;
        barrier(CLK_LOCAL_MEM_FENCE);
        atomic_min(&group_next, mine);
#else
        /* Deepest chunk first: a depth-first walk over chunks keeps the pending lists short;
         * a chunk may be loaded again when a shallower one defers into it later. */
        int mine = -1;
        for (int i = 0; i < npend; ++i)
            mine = max(mine, node_chunk[pending[i]]);
        if (lid == 0)
            group_next = -1;
        barrier(CLK_LOCAL_MEM_FENCE);
        atomic_max(&group_next, mine);
#endif
        barrier(CLK_LOCAL_MEM_FENCE);
        int c = group_next;
        if (c == INT_MAX || c < 0)
            break;
        int c0 = chunk_begin[c], c_count = chunk_begin[c + 1] - c0;
        for (int i = lid; i < c_count; i += lsize)
            chunk_nodes[i] = nodes[c0 + i];
        for (int i = lid; i < c_count * POWER_FLOATS; i += lsize)
            chunk_power[i] = node_power[POWER_FLOATS * c0 + i];
        barrier(CLK_LOCAL_MEM_FENCE);
#if PBGI_COUNTERS
        counters[4] += 1;
#endif
        /* Take this chunk's pending nodes onto a private stack; keep the others. */
        int stack[STACK_SIZE];
        int sp = 0, keep = 0;
        for (int i = 0; i < npend; ++i) {
            int ni = pending[i];
            if (node_chunk[ni] != c)
                pending[keep++] = ni;
            else if (sp < STACK_SIZE)
                stack[sp++] = ni;
            else
                atomic_or(error, ERROR_STACK_OVERFLOW);
        }
        npend = keep;
        while (sp > 0) {
            int ni = stack[--sp];
            pbgi_node nd = chunk_nodes[ni - c0];
            UNION_VISIT(ni);
            float3 w, he;
            float y[PBGI_SH_COEFFS], area, omega, dist;
            int what = node_test(&nd, x, N, max_solid_angle, limits, &w, y, &area, &omega,
                             &dist, &he);
            what = open_if_behind(&rc, what, &nd, w, he, x, T, B, N);
            if (what == NODE_SKIP)
                continue;
            if (what == NODE_SPLAT) {
                float power[POWER_FLOATS];
#if CUBE_RGB
                for (int k = 0; k < POWER_FLOATS; ++k)
                    power[k] = chunk_power[POWER_FLOATS * (ni - c0) + k];
#endif
                splat_counted(&rc, &nd, power, y, w, area, omega, dist, he, T, B, N,
                              pixel_weight + NPIX, counters, &completeness);
                continue;
            }
            if (nd.first_child >= 0) {
                for (int k = 1; k >= 0; --k) {
                    int child = nd.first_child + k;
                    if (node_chunk[child] == c) {
                        if (sp < STACK_SIZE)
                            stack[sp++] = child;
                        else
                            atomic_or(error, ERROR_STACK_OVERFLOW);
                    } else if (npend < PENDING_SIZE) {
                        pending[npend++] = child; /* its chunk comes later in the sweep */
                    } else {
                        atomic_or(error, ERROR_PENDING_OVERFLOW);
                    }
                }
                continue;
            }
            draw_leaf(&rc, &nd, surfels, surfel_radiance, x, T, B, N, limits, pixel_weight + NPIX,
                      counters, &completeness);
        }
        barrier(CLK_LOCAL_MEM_FENCE); /* everyone is done with this chunk before the next */
    }
    UNION_END();
    if (active)
        finish_receiver(&rc, completeness, counters, G, gid, pixel_weight, out, counters_out);
}
#endif

#ifdef CONSTANT_CHUNKS
/* The paper's chunked traversal with each chunk bound as a __constant buffer (docs/design.md section 6):
 * one launch per chunk that a receiver of the batch needs, in chunk order (the host skips the
 * others, reading each chunk's range of receivers that deferred a node into it). Between
 * launches a receiver keeps in global memory its queue of deferred nodes (PENDING_SIZE
 * entries) and its raster cube, which it draws into where it lies (this build has
 * RASTER_SPACE=__global): copying the whole cube in and out at every chunk moved 1.5 TB at
 * 500k receivers (BENCHMARKS.md). Queues and counters are receiver-minor on GPUs
 * (STATE_INTERLEAVED: index f * stride + r, coalesced across a work-group) and receiver-major
 * on CPUs. A receiver whose queue would overflow stops (queue length -1) and is gathered again
 * by the host with the stack traversal. */
#ifndef STATE_INTERLEAVED
#define STATE_INTERLEAVED 1
#endif
/* Field f of receiver r in a per-receiver array of `width` fields (stride: batch capacity). */
#if STATE_INTERLEAVED
#define SIDX(f, r, width) ((size_t)(f) * stride + (r))
#else
#define SIDX(f, r, width) ((size_t)(r) * (width) + (f))
#endif

/* Starts a batch: cleared cubes, queues holding the root, counters zero. */
__kernel void constant_init(const int count, const int stride, __global raster_cube *cubes,
                            __global int *queue, __global int *qlen, __global int *next_chunk,
                            __global int *counters)
{
    int r = get_global_id(0);
    if (r >= count)
        return;
    raster_clear(cubes + r);
#if PBGI_COMPLETENESS
    cubes[r].front_z[0] = 0.0f; /* test mode: the area sum */
#endif
    queue[SIDX(0, r, PENDING_SIZE)] = 0;
    qlen[r] = 1;
    next_chunk[r] = 0;
#if PBGI_COUNTERS
    for (int k = 0; k < COUNTERS + 1; ++k)
        counters[SIDX(k, r, COUNTERS + 1)] = 0;
#endif
}

/* One chunk c (nodes c0 .. c0 + c_count - 1, in chunk_nodes / chunk_power) for the receivers
 * lo + global id of the batch whose earliest deferred chunk is c. */
__kernel void gather_chunked_constant(
    const int first, const int count, const int lo, const int stride,
    __global const float *receiver_position, __global const float *receiver_normal,
    __constant const pbgi_node *chunk_nodes, __constant const float *chunk_power,
    const int c, const int c0, const int c_count,
    __global const int *node_chunk,          /* K: chunk of each node */
    __global const pbgi_surfel *surfels, __global const float *surfel_radiance,
    __constant const float *pixel_weight, const float max_solid_angle, const float offset,
    const float max_distance,
    __global raster_cube *cubes, __global int *queue, __global int *qlen,
    __global int *next_chunk,
    __global int *chunk_range,               /* 2 * C: lowest, highest receiver needing it */
    __global int *counters_state,            /* (COUNTERS + 1) * stride, with PBGI_COUNTERS */
    __global uint *union_bits,               /* UNION_WORDS per work-group, with counters */
    const int group_size, __global int *error)
{
    int r = lo + get_global_id(0);
    if (r >= count || next_chunk[r] != c)
        return;
    float3 x, T, B, N, G;
    receiver_frame(first + r, receiver_position, receiver_normal, offset, &x, &T, &B, &N, &G);
    const float2 limits = (float2)(max_distance, PBGI_CONTACT ? 2.0f * offset : 0.0f);
    __global raster_cube *rc = cubes + r;
    bool drew = false;
    int counters[COUNTERS] = {0, 0, 0, 0, 0, 0};
    float completeness = 0.0f;
#if PBGI_COUNTERS
    __global uint *bits = union_bits + (size_t)(r / group_size) * UNION_WORDS;
#endif
    int len = qlen[r], tail = len, keep = 0, last = -1;
    bool overflow = false;
    for (int i = 0; i < len && !overflow; ++i) {
        int e = queue[SIDX(i, r, PENDING_SIZE)];
        if (e < c0 || e >= c0 + c_count) {
            queue[SIDX(keep++, r, PENDING_SIZE)] = e;
            continue;
        }
        int stack[STACK_SIZE];
        int sp = 0;
        stack[sp++] = e;
        while (sp > 0) {
            int ni = stack[--sp];
            pbgi_node nd = chunk_nodes[ni - c0];
#if PBGI_COUNTERS
            counters[0] += 1;
            atomic_or(&bits[(ni & 0xFFFF) >> 5], 1u << (ni & 31));
#endif
            float3 w, he;
            float y[PBGI_SH_COEFFS], area, omega, dist;
            int what = node_test(&nd, x, N, max_solid_angle, limits, &w, y, &area, &omega,
                             &dist, &he);
            what = open_if_behind(rc, what, &nd, w, he, x, T, B, N);
            if (what == NODE_SKIP)
                continue;
            if (what == NODE_OPEN && nd.first_child >= 0) {
                for (int k = 1; k >= 0; --k) {
                    int child = nd.first_child + k;
                    if (child >= c0 && child < c0 + c_count) {
                        if (sp < STACK_SIZE)
                            stack[sp++] = child;
                        else
                            atomic_or(error, ERROR_STACK_OVERFLOW);
                    } else if (tail < PENDING_SIZE) {
                        queue[SIDX(tail++, r, PENDING_SIZE)] = child;
                        int cc = node_chunk[child];
                        if (cc != last) { /* siblings mostly share a chunk */
                            atomic_min(&chunk_range[2 * cc], r);
                            atomic_max(&chunk_range[2 * cc + 1], r);
                            last = cc;
                        }
                    } else {
                        overflow = true;
                    }
                }
                continue;
            }
            drew = true;
            if (what == NODE_SPLAT) {
                float power[POWER_FLOATS];
#if CUBE_RGB
                for (int k = 0; k < POWER_FLOATS; ++k)
                    power[k] = chunk_power[POWER_FLOATS * (ni - c0) + k];
#endif
                splat_counted(rc, &nd, power, y, w, area, omega, dist, he, T, B, N,
                              pixel_weight + NPIX, counters, &completeness);
            } else {
                draw_leaf(rc, &nd, surfels, surfel_radiance, x, T, B, N, limits, pixel_weight + NPIX,
                          counters, &completeness);
            }
        }
    }
    if (overflow) { /* the host redoes this receiver with the stack traversal */
        qlen[r] = -1;
        next_chunk[r] = INT_MAX;
        atomic_or(error, ERROR_PENDING_OVERFLOW);
        return;
    }
    /* Close the gap between the kept entries and the ones deferred by this chunk. */
    int nxt = INT_MAX;
    for (int i = 0; i < keep; ++i)
        nxt = min(nxt, node_chunk[queue[SIDX(i, r, PENDING_SIZE)]]);
    for (int i = len; i < tail; ++i) {
        int e = queue[SIDX(i, r, PENDING_SIZE)];
        queue[SIDX(keep++, r, PENDING_SIZE)] = e;
        nxt = min(nxt, node_chunk[e]);
    }
    qlen[r] = keep;
    next_chunk[r] = nxt;
#if PBGI_COUNTERS
    for (int k = 0; k < 4; ++k)
        counters_state[SIDX(k, r, COUNTERS + 1)] += counters[k];
    counters_state[SIDX(4, r, COUNTERS + 1)] += 1;          /* chunks it worked in */
    counters_state[SIDX(COUNTERS, r, COUNTERS + 1)] += drew; /* chunks it drew in */
#endif
#if PBGI_COMPLETENESS
    rc->front_z[0] += completeness;
#endif
}

/* Ends a batch: E / pi from each receiver's cube (or the area sum in test mode), counters. */
__kernel void constant_finish(const int count, const int stride,
                              __global const raster_cube *cubes,
                              __global const float *receiver_position,
                              __global const float *receiver_normal,
                              __constant const float *pixel_weight, __global float *out,
                              __global const int *counters_state, __global int *counters_out)
{
    int r = get_global_id(0);
    if (r >= count)
        return;
    float3 x, T, B, N, G;
    receiver_frame(r, receiver_position, receiver_normal, 0.0f, &x, &T, &B, &N, &G);
#if PBGI_COUNTERS
    for (int k = 0; k < COUNTERS; ++k)
        counters_out[COUNTERS * r + k] = counters_state[SIDX(k, r, COUNTERS + 1)];
#endif
#if PBGI_COMPLETENESS
    vstore3((float3)(cubes[r].front_z[0]), r, out);
#else
    vstore3(raster_integrate(cubes + r, pixel_weight, G) * M_1_PI_F, r, out);
#endif
}
#endif
