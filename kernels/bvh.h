/* Triangle BVH: node record, any-hit occlusion query for shadow rays, and a closest-hit query
 * that says which side of a surface a ray meets (enclosed receivers).
 *
 * Layout comes from addon/core/bvh.py (BVH_NODE_DTYPE, TriangleBVH); tests/cl/test_bvh.py
 * checks sizeof/offsetof on the device. Nodes are in level order with the two children of an
 * inner node adjacent (first, first + 1); a leaf holds `count` >= 1 triangles starting at
 * `first` in tree order. Triangles are three float4 rows each: v0, e1 = v1 - v0, e2 = v2 - v0.
 *
 * Include from any kernel file: the functions are `static inline` and use no globals. Options:
 *   BVH_STACK_SIZE  entries of the per-ray traversal stack (default 64; the host checks the tree
 *                   depth against it, and overflow sets PBGI_ERROR_BVH_STACK in `error`).
 *   BVH_HIT_TIE     relative distance within which two closest hits tie (direct.py).
 */
#ifndef PBGI_BVH_H
#define PBGI_BVH_H

#ifndef BVH_STACK_SIZE
#define BVH_STACK_SIZE 64
#endif
#ifndef BVH_HIT_TIE
#error "bvh.h: BVH_HIT_TIE comes from addon/core/direct.py"
#endif


typedef struct {
    float lo[3];
    int first;   /* inner: left child (right = first + 1); leaf: first triangle */
    float hi[3];
    int count;   /* leaf: triangles (>= 1); inner: 0 */
} BvhNode;

/* 1/d with zero components replaced by a huge finite value of the same sign, so the slab test
 * never computes 0 * inf = NaN. */
static inline float3 bvh_safe_inv(float3 d)
{
    const float big = 1e30f;
    float3 r;
    r.x = fabs(d.x) > 1e-30f ? 1.0f / d.x : copysign(big, d.x);
    r.y = fabs(d.y) > 1e-30f ? 1.0f / d.y : copysign(big, d.y);
    r.z = fabs(d.z) > 1e-30f ? 1.0f / d.z : copysign(big, d.z);
    return r;
}

/* Slab test of the ray segment (0, tmax) against a node's box; *tnear = entry distance. */
static inline int bvh_box_hit(const __global BvhNode *node, float3 org, float3 inv_dir,
                              float tmax, float *tnear)
{
    const float3 lo = (float3)(node->lo[0], node->lo[1], node->lo[2]);
    const float3 hi = (float3)(node->hi[0], node->hi[1], node->hi[2]);
    const float3 t0 = (lo - org) * inv_dir;
    const float3 t1 = (hi - org) * inv_dir;
    const float3 tmin3 = fmin(t0, t1);
    const float3 tmax3 = fmax(t0, t1);
    const float enter = fmax(fmax(tmin3.x, tmin3.y), fmax(tmin3.z, 0.0f));
    const float leave = fmin(fmin(tmax3.x, tmax3.y), fmin(tmax3.z, tmax));
    *tnear = enter;
    return enter <= leave;
}

/* Moller-Trumbore, two-sided: the distance t along org + t * dir to triangle `tri` (3 float4
 * rows), or 0 for a miss; *det gets the determinant, whose sign says the side: det > 0 when
 * the ray meets the front (det = -dot(dir, e1 x e2)). */
static inline float bvh_triangle_t(float3 org, float3 dir, const __global float4 *tri,
                                   float *det)
{
    const float3 v0 = tri[0].xyz;
    const float3 e1 = tri[1].xyz;
    const float3 e2 = tri[2].xyz;
    const float3 pv = cross(dir, e2);
    *det = dot(e1, pv);
    if (*det == 0.0f)
        return 0.0f;
    const float inv_det = 1.0f / *det;
    const float3 tv = org - v0;
    const float u = dot(tv, pv) * inv_det;
    if (u < 0.0f || u > 1.0f)
        return 0.0f;
    const float3 qv = cross(tv, e1);
    const float v = dot(dir, qv) * inv_det;
    if (v < 0.0f || u + v > 1.0f)
        return 0.0f;
    const float t = dot(e2, qv) * inv_det;
    return t > 0.0f ? t : 0.0f;
}

/* Does the ray hit triangle `tri` at 0 < t < tmax? */
static inline int bvh_triangle_hit(float3 org, float3 dir, float tmax,
                                   const __global float4 *tri)
{
    float det;
    const float t = bvh_triangle_t(org, dir, tri, &det);
    return t > 0.0f && t < tmax;
}

/* The traversal the queries share, along org + t * dir, 0 < t < tmax (dir need not be unit;
 * t is in its units). front_only: only triangles the ray meets on their front count. any_hit:
 * stop at the first triangle found and return 1. Otherwise the
 * closest hit: 1 when the ray meets its front, -1 its back, 0 for no hit; boxes beyond the
 * best hit so far are pruned. Hits within BVH_HIT_TIE (relative) of each other tie, and a
 * back wins the tie: coincident faces (a box's bottom on the floor, met from inside the box)
 * face each other, and the ray comes from inside the object whose back it meets. Children
 * are visited near first, so the far one waits on the stack: at most one entry per level. On overflow the traversal stops (as a miss, or with the
 * best hit so far) and `error` gets PBGI_ERROR_BVH_STACK, which the host turns into an
 * exception. A closest-hit query leaves the hit's distance in *hit_t and its triangle (tree
 * order) in *hit_tri, untouched for no hit. */
static inline int bvh_trace(float3 org, float3 dir, float tmax, int any_hit, int two_sided,
                            int front_only, const __global BvhNode *nodes, int node_count,
                            const __global float4 *tris, __global int *error, float *hit_t,
                            int *hit_tri)
{
    if (node_count <= 0)
        return 0;
    const float3 inv_dir = bvh_safe_inv(dir);
    float tnear;
    if (!bvh_box_hit(nodes, org, inv_dir, tmax, &tnear))
        return 0;
    int stack[BVH_STACK_SIZE];
    int sp = 0;
    int node = 0;
    float best = tmax;
    int facing = 0;
    for (;;) {
        const __global BvhNode *nd = nodes + node;
        const int first = nd->first;
        const int count = nd->count;
        int next = -1;
        if (count > 0) {
            for (int k = 0; k < count; ++k) {
                float det;
                const float t = bvh_triangle_t(org, dir, tris + 3 * (first + k), &det);
                if (!(t > 0.0f) || (front_only && det <= 0.0f))
                    continue;
                if (any_hit) {
                    if (t < best)
                        return 1;
                    continue;
                }
                /* v0.w: TWO_SIDED (bvh.py), a back that counts as a front when two_sided
                 * is set */
                const int side = (det > 0.0f || (two_sided && tris[3 * (first + k)].w > 0.0f))
                    ? 1 : -1;
                const int nearer = facing < 0 && side > 0
                    ? t < best * (1.0f - BVH_HIT_TIE)       /* a front must beat a back */
                    : t < best || (facing > 0 && side < 0 && t < tmax
                                   && t <= best * (1.0f + BVH_HIT_TIE));
                if (nearer) {
                    best = t;
                    *hit_t = t;
                    *hit_tri = first + k;
                    facing = side;
                }
            }
        } else {
            float t0, t1;
            /* a back just beyond a front hit may still win its tie */
            const float reach = facing > 0 ? fmin(best * (1.0f + BVH_HIT_TIE), tmax) : best;
            const int h0 = bvh_box_hit(nodes + first, org, inv_dir, reach, &t0);
            const int h1 = bvh_box_hit(nodes + first + 1, org, inv_dir, reach, &t1);
            if (h0 && h1) {
                if (sp >= BVH_STACK_SIZE) {
                    atomic_or(error, PBGI_ERROR_BVH_STACK);
                    return facing;
                }
                stack[sp++] = t0 <= t1 ? first + 1 : first;
                next = t0 <= t1 ? first : first + 1;
            } else if (h0) {
                next = first;
            } else if (h1) {
                next = first + 1;
            }
        }
        if (next < 0) {
            if (sp == 0)
                return facing;
            next = stack[--sp];
        }
        node = next;
    }
}

/* Any-hit: 1 if some triangle blocks the segment org + t * dir, 0 < t < tmax. */
static inline int bvh_occluded(float3 org, float3 dir, float tmax,
                               const __global BvhNode *nodes, int node_count,
                               const __global float4 *tris, __global int *error)
{
    float t;
    int tri;
    return bvh_trace(org, dir, tmax, 1, 1, 0, nodes, node_count, tris, error, &t, &tri);
}

/* Any-hit on fronts only: 1 if the segment org + t * dir, 0 < t < tmax, meets some triangle on
 * its front side (direct.cl: a surface facing against a point, at the point). */
static inline int bvh_front_hit(float3 org, float3 dir, float tmax,
                                const __global BvhNode *nodes, int node_count,
                                const __global float4 *tris, __global int *error)
{
    float t;
    int tri;
    return bvh_trace(org, dir, tmax, 1, 0, 1, nodes, node_count, tris, error, &t, &tri);
}

/* Closest hit: which side of the nearest triangle the ray meets (1 front, -1 back, 0 none).
 * two_sided: the back of a TWO_SIDED triangle (an emitter) counts as a front. */
static inline int bvh_first_facing(float3 org, float3 dir, float tmax, int two_sided,
                                   const __global BvhNode *nodes, int node_count,
                                   const __global float4 *tris, __global int *error)
{
    float t;
    int tri;
    return bvh_trace(org, dir, tmax, 0, two_sided, 0, nodes, node_count, tris, error, &t,
                     &tri);
}

/* Closest hit on a front: the nearest triangle (tree order) the ray meets on its front within
 * tmax, or -1; *hit_t its distance. */
static inline int bvh_closest_front(float3 org, float3 dir, float tmax,
                                    const __global BvhNode *nodes, int node_count,
                                    const __global float4 *tris, __global int *error,
                                    float *hit_t)
{
    int tri = -1;
    *hit_t = tmax;
    bvh_trace(org, dir, tmax, 0, 0, 1, nodes, node_count, tris, error, hit_t, &tri);
    return tri;
}

#endif /* PBGI_BVH_H */
