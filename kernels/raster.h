/* The raster cube (microbuffer) of one receiver: pixel layout, splatting, compositing.
 *
 * The cube is aligned with the receiver's tangent frame (T, B, N). Only the hemisphere above N
 * matters, so it holds the top face (+N, RES x RES pixels) and the upper halves of the four side
 * faces (+T, -T, +B, -B; RES x RES/2 pixels each): NPIX = 3 * RES * RES pixels.
 * Face coordinates (a, b) are the direction divided by its component along the face axis;
 * a, b in [-1, 1] on the top face and a in [-1, 1], b in [0, 1] (b = height above the horizon)
 * on the side faces. Pixel edge D = 2 / RES on every face.
 *
 * Compositing: each pixel keeps a front layer (depth range, coverage, premultiplied RGB) and a
 * back layer (coverage, RGB, nearest depth) that sums what lies behind it, except what lies
 * more than BACK_TOL behind the back layer's nearest once the back layer fills the pixel
 * (hidden twice). A fragment (a depth range: its depth +- the primitive's extent along the
 * view direction) overlapping the front range, give or take DEPTH_TOL (relative), or lying on
 * the front layer's plane (PLANE_JOINS), adds to the front layer (pieces of one surface add
 * up), a farther one adds to the back layer, a nearer one pushes the front layer back and
 * becomes the new front. A pixel shows the front layer plus as much of the back layer as fits
 * in the coverage the front leaves free (coverages add; they are not multiplied, so pieces of
 * one surface that land in both layers still fill the pixel). A front layer that fills the
 * pixel (FRONT_FILLS of it), PLANE_FILLS of it or more by one plane, hides every fragment
 * whose box lies wholly behind that plane, whatever its depth range (the traversal opens a cluster
 * centered behind it, gather.cl open_if_behind):
 * depth ranges alone let a lit room beyond a wall join the wall's layer. A fragment that faces
 * away from the receiver (black: the far side of a slab, a box's back) and does not lie in
 * front of a front layer holding a fragment that faces the receiver is hidden: a closed
 * surface's back faces lie behind its front faces, and added to the front layer's coverage
 * they hid what the pixel shows past the surface's edge (a ceiling's hot spot seen past a
 * table's edge read 0.8x of Cycles). Back faces with no facing surface in front of them (a
 * receiver inside another box, at a contact) still cover. addon/core/gather_reference.py is
 * the numpy twin.
 */
#ifndef PBGI_RASTER_H
#define PBGI_RASTER_H

/* Address space of the cubes the functions below draw into: private (empty) by default;
 * the __constant-chunk gather keeps every receiver's cube in __global memory between launches
 * and builds with RASTER_SPACE=__global (OpenCL C 1.2 has no generic address space). */
#ifndef RASTER_SPACE
#define RASTER_SPACE
#endif

#ifndef RES
#define RES 8
#endif
#define HALF_RES (RES / 2)
#define NPIX (3 * RES * RES)
#define PIX_D (2.0f / RES)
/* The rule constants below come from addon/core/gather_rules.py, their one home (the numpy
 * twin uses the same): every build passes them as -D options. */
#if !defined(DEPTH_TOL) || !defined(BACK_TOL) || !defined(PLANE_SAME_COS) || \
    !defined(PLANE_TOL) || !defined(PLANE_FILLS) || !defined(GEO_SAME_COS) || \
    !defined(SUBS) || !defined(DISK_SPREAD) || !defined(PLANE_JOINS) || !defined(FRONT_FILLS) || \
    !defined(RECT_SPLATS) || !defined(RECT_MIN) || !defined(RECT_MAX) || !defined(BLACK_HIDDEN)
#error "raster.h: DEPTH_TOL, BACK_TOL, PLANE_*, FRONT_FILLS, GEO_SAME_COS, SUBS, DISK_SPREAD, RECT_*: gather_rules.py"
#endif
#ifndef CLAMP_FRONT
#define CLAMP_FRONT 0
#endif

/* CUBE_HALF: coverages and colors stored as half floats (depths stay float): a cube of 7
 * floats' worth per pixel instead of 11, for devices where the cube lives in slow memory
 * (NVIDIA keeps private arrays in local memory). Sums lose precision (11-bit mantissas) and
 * values above 65504 overflow: an option to measure, off by default. */
#ifndef CUBE_HALF
#define CUBE_HALF 0
#endif
#if CUBE_HALF
typedef ushort cube_value;
#define CUBE_GET(arr, i) vload_half((i), (const RASTER_SPACE half *)(arr))
#define CUBE_SET(arr, i, v) vstore_half((v), (i), (RASTER_SPACE half *)(arr))
#else
typedef float cube_value;
#define CUBE_GET(arr, i) ((arr)[i])
#define CUBE_SET(arr, i, v) ((arr)[i] = (v))
#endif
#define CUBE_ADD(arr, i, v) CUBE_SET(arr, i, CUBE_GET(arr, i) + (v))

/* CUBE_PARTS: the cube's pixels split into that many runs of PART_PIX consecutive pixels (whole
 * rows: the top face's halves and the side faces at 6), each drawn by its own work-item that
 * walks the whole tree and keeps only its part (raster_add drops other pixels). Every pixel
 * composites on its own, so the parts' sums give the one-cube result: on GPUs the small state
 * stays in cache and small bakes fill the card (gather.py `cube_parts`). */
#ifndef CUBE_PARTS
#define CUBE_PARTS 1
#endif
#define PART_PIX (NPIX / CUBE_PARTS)
#if NPIX % CUBE_PARTS != 0 || PART_PIX % RES != 0
#error "raster.h: CUBE_PARTS must cut the cube into runs of whole rows"
#endif

/* The AO bake (PBGI_OCCLUSION) reads coverage only: its cube keeps no colors, which makes the
 * state a work-item carries a quarter smaller and drops the color work of every splat. */
#ifndef PBGI_OCCLUSION
#define PBGI_OCCLUSION 0
#endif
#define CUBE_RGB (!PBGI_OCCLUSION)

typedef struct {
    float front_z[PART_PIX];    /* depth range of the front layer */
    float front_zmax[PART_PIX];
    cube_value front_cov[PART_PIX];
#if CUBE_RGB
    cube_value front_rgb[3 * PART_PIX];
#endif
    cube_value back_cov[PART_PIX];
#if CUBE_RGB
    cube_value back_rgb[3 * PART_PIX];
#endif
    float back_z[PART_PIX];     /* nearest depth in the back layer */
    float front_plane[4 * PART_PIX]; /* the front layer's largest flat fragment: n (world), d */
    float front_plane_cov[PART_PIX]; /* its coverage; 0: no plane */
    float front_facing[PART_PIX];    /* > 0: the front layer holds a fragment facing the
                                      * receiver; its black coverage: raster_add */
#if CUBE_PARTS > 1
    int first; /* the cube pixel this part starts at */
#endif
} raster_cube;

#if CUBE_PARTS > 1
#define PART_FIRST(rc) ((rc)->first)
#else
#define PART_FIRST(rc) 0
#endif

/* Rows *j0..*j1 of face `face` that the cube (part) holds; false if none. */
inline bool part_rows(const RASTER_SPACE raster_cube *rc, int face, int *j0, int *j1)
{
    *j0 = 0;
    *j1 = (face == 0 ? RES : HALF_RES) - 1;
#if CUBE_PARTS > 1
    /* Parts are whole rows, so these divisions are exact. */
    const int base = face == 0 ? 0 : RES * RES + (face - 1) * RES * HALF_RES;
    *j0 = max(*j0, (rc->first - base) / RES);
    *j1 = min(*j1, (rc->first + PART_PIX - base) / RES - 1);
#endif
    return *j0 <= *j1;
}

inline void raster_clear(RASTER_SPACE raster_cube *rc)
{
    for (int p = 0; p < PART_PIX; ++p) {
        rc->front_z[p] = INFINITY;
        rc->front_zmax[p] = INFINITY;
        CUBE_SET(rc->front_cov, p, 0.0f);
        CUBE_SET(rc->back_cov, p, 0.0f);
        rc->back_z[p] = INFINITY;
        rc->front_plane_cov[p] = 0.0f;
        rc->front_facing[p] = 0.0f;
    }
#if CUBE_RGB
    for (int p = 0; p < 3 * PART_PIX; ++p) {
        CUBE_SET(rc->front_rgb, p, 0.0f);
        CUBE_SET(rc->back_rgb, p, 0.0f);
    }
#endif
}

/* Everything covered by black at depth 0 (contact: raster_integrate then reads 0). */
inline void raster_cover_all(RASTER_SPACE raster_cube *rc)
{
    for (int p = 0; p < PART_PIX; ++p) {
        CUBE_SET(rc->front_cov, p, 1.0f);
        rc->front_z[p] = 0.0f;
        rc->front_zmax[p] = 0.0f;
        rc->front_plane_cov[p] = 0.0f;
        rc->front_facing[p] = 0.0f;
        CUBE_SET(rc->back_cov, p, 0.0f);
    }
#if CUBE_RGB
    for (int p = 0; p < 3 * PART_PIX; ++p) {
        CUBE_SET(rc->front_rgb, p, 0.0f);
        CUBE_SET(rc->back_rgb, p, 0.0f);
    }
#endif
}

/* The plane with unit normal n (world) through a point whose offset from the receiver has
 * component d along n, as raster_add takes it: flipped so that its w is >= 0 (w = 0: through
 * the receiver, which raster_add treats as no plane). */
inline float4 oriented_plane(float3 n, float d)
{
    return d >= 0.0f ? (float4)(n, d) : (float4)(-n, -d);
}

/* The front layer keeps the plane of its largest flat fragment and the coverage of that plane's
 * pieces (coplanar fragments add to it; a fragment on another plane with more coverage takes
 * its place). */
inline void raster_keep_plane(RASTER_SPACE raster_cube *rc, int p, float cov, float4 plane,
                              bool replace)
{
    if (!replace && plane.w > 0.0f && rc->front_plane_cov[p] > 0.0f) {
        float4 fp = vload4(p, rc->front_plane);
        if (fp.x * plane.x + fp.y * plane.y + fp.z * plane.z > PLANE_SAME_COS
                && fabs(fp.w - plane.w) <= PLANE_TOL * fp.w) {
            rc->front_plane_cov[p] += cov; /* another piece of the same plane */
            return;
        }
    }
    if (plane.w > 0.0f && (replace || cov > rc->front_plane_cov[p])) {
        vstore4(plane, p, rc->front_plane);
        rc->front_plane_cov[p] = cov;
    } else if (replace) {
        rc->front_plane_cov[p] = 0.0f;
    }
}

/* Whether pixel p's (part-local) front layer fills it, PLANE_FILLS of it by its plane: what lies
 * wholly behind that plane is hidden (raster_add, raster_behind_front). */
inline bool raster_front_fills(const RASTER_SPACE raster_cube *rc, int p)
{
    return CUBE_GET(rc->front_cov, p) >= FRONT_FILLS && rc->front_plane_cov[p] >= PLANE_FILLS;
}

/* One fragment: coverage cov of pixel p, radiance col, depth z +- extent; its plane
 * (plane.xyz: unit normal in world space, plane.w = d > 0: the plane n . (q - x) = d with the
 * receiver x on its near side; w <= 0: not flat) and its box (center box_c relative to x, half
 * extents box_he; box_he.x < 0: none, never hidden by a plane); facing: it faces the
 * receiver (false: a back face, drawn black). */
inline void raster_add(RASTER_SPACE raster_cube *rc,
                       int p, float cov, float3 col, float z, float extent, float4 plane,
                       float3 box_c, float3 box_he, bool facing)
{
#if CUBE_PARTS > 1
    p -= rc->first; /* from here on the pixel's index in this part */
    if ((uint)p >= (uint)PART_PIX)
        return;
#endif
    if (!(cov > 0.0f))
        return;
    float zlo = z - extent, zhi = z + extent;
    /* Behind the plane of a front layer that fills the pixel: hidden, however far its depth
     * range reaches forward (a lit ceiling beyond a wall, seen at an angle, overlapped the
     * wall's depth range and was added to the wall's layer: light leaked through walls). The
     * whole fragment's box must lie behind the plane, so surfaces that meet the front's
     * (a corner, a curved surface's pieces) still add up. */
    if (box_he.x >= 0.0f && raster_front_fills(rc, p)) {
        float4 fp = vload4(p, rc->front_plane);
        float3 n = (float3)(fp.x, fp.y, fp.z);
        if (dot(n, box_c) - dot(fabs(n), box_he) > fp.w * (1.0f + PLANE_TOL))
            return;
    }
    /* A back face not in front of a front layer that holds a surface facing the receiver:
     * that surface hides it (the far side of a slab, the top of a table seen from below). */
    const bool overlaps = zhi >= rc->front_z[p] * (1.0f - DEPTH_TOL);
    if (overlaps && !facing && rc->front_facing[p] > 0.0f)
        return;
    /* A flat fragment on the front layer's plane joins it whatever its depth range (the far
     * pieces of a floor seen at a grazing angle; PLANE_JOINS, gather_rules.py). */
    bool same_plane = false;
#if PLANE_JOINS
    if (plane.w > 0.0f && rc->front_plane_cov[p] > 0.0f
            && facing == (rc->front_facing[p] > 0.0f)) {
        float4 fp = vload4(p, rc->front_plane);
        same_plane = fp.x * plane.x + fp.y * plane.y + fp.z * plane.z > PLANE_SAME_COS
                     && fabs(fp.w - plane.w) <= PLANE_TOL * fp.w;
    }
#endif
    if (!same_plane && zlo > rc->front_zmax[p] * (1.0f + DEPTH_TOL)) {
        /* Behind a back layer that already fills the pixel: hidden twice over (the bright
         * room beyond a thick wall showed through the gaps of its near face). */
        if (CUBE_GET(rc->back_cov, p) >= 1.0f && zlo > rc->back_z[p] * (1.0f + BACK_TOL))
            return;
        rc->back_z[p] = fmin(rc->back_z[p], zlo);
        CUBE_ADD(rc->back_cov, p, cov);
#if CUBE_RGB
        CUBE_ADD(rc->back_rgb, 3 * p + 0, cov * col.x);
        CUBE_ADD(rc->back_rgb, 3 * p + 1, cov * col.y);
        CUBE_ADD(rc->back_rgb, 3 * p + 2, cov * col.z);
#endif
    } else if (overlaps || same_plane) {
        float added = cov;
#if BLACK_HIDDEN
        /* front_facing > 0: a facing fragment is in the layer, and 1 + the black coverage
         * left; <= 0: none yet, and minus the black coverage. A facing fragment joining
         * hides as much of the layer's black as it covers: back faces drawn before the
         * faces in front of them (a box's underside seen from above, drawn before its top)
         * stay hidden as they would drawn after (BLACK_HIDDEN, gather_rules.py). */
        float black = rc->front_facing[p] > 0.0f ? rc->front_facing[p] - 1.0f
                                                 : -rc->front_facing[p];
        if (facing) {
            const float hide = fmin(cov, black);
            added = cov - hide;
            rc->front_facing[p] = 1.0f + black - hide;
        } else {
            rc->front_facing[p] = -(black + cov); /* no facing fragment yet (above) */
        }
#else
        if (facing)
            rc->front_facing[p] = 1.0f;
#endif
        rc->front_z[p] = fmin(rc->front_z[p], zlo);
        rc->front_zmax[p] = fmax(rc->front_zmax[p], zhi);
        raster_keep_plane(rc, p, cov, plane, false);
        CUBE_ADD(rc->front_cov, p, added);
#if CUBE_RGB
        CUBE_ADD(rc->front_rgb, 3 * p + 0, cov * col.x);
        CUBE_ADD(rc->front_rgb, 3 * p + 1, cov * col.y);
        CUBE_ADD(rc->front_rgb, 3 * p + 2, cov * col.z);
#endif
    } else {
        rc->back_z[p] = fmin(rc->back_z[p], rc->front_z[p]);
        CUBE_ADD(rc->back_cov, p, CUBE_GET(rc->front_cov, p));
#if CUBE_RGB
        CUBE_ADD(rc->back_rgb, 3 * p + 0, CUBE_GET(rc->front_rgb, 3 * p + 0));
        CUBE_ADD(rc->back_rgb, 3 * p + 1, CUBE_GET(rc->front_rgb, 3 * p + 1));
        CUBE_ADD(rc->back_rgb, 3 * p + 2, CUBE_GET(rc->front_rgb, 3 * p + 2));
#endif
        rc->front_z[p] = zlo;
        rc->front_zmax[p] = zhi;
        rc->front_facing[p] = facing ? 1.0f : (BLACK_HIDDEN ? -cov : 0.0f);
        raster_keep_plane(rc, p, cov, plane, true);
        CUBE_SET(rc->front_cov, p, cov);
#if CUBE_RGB
        CUBE_SET(rc->front_rgb, 3 * p + 0, cov * col.x);
        CUBE_SET(rc->front_rgb, 3 * p + 1, cov * col.y);
        CUBE_SET(rc->front_rgb, 3 * p + 2, cov * col.z);
#endif
    }
}

/* Sum over the cube's (part's) pixels of the composited radiance times the pixel's
 * cosine-weighted solid angle.
 * pixel_weight holds NPIX cosine-weighted solid angles, NPIX solid angles, then the NPIX unit
 * directions of the pixel centers (local frame). Pixels whose center lies below the plane of
 * the geometric normal g (local frame) are dropped, as Cycles drops diffuse directions below
 * the geometric surface: at a smooth-shaded edge the shading normal leans over the edge, but
 * light arrives only from above the face itself. */
inline float3 raster_integrate(const RASTER_SPACE raster_cube *rc,
                               __constant const float *pixel_weight, float3 g)
{
    float3 e = (float3)(0.0f);
    const bool masked = g.z < GEO_SAME_COS;
#if PBGI_OCCLUSION
    /* Ambient occlusion: what the layers leave uncovered, cosine-weighted; directions below
     * the face's plane count as covered (Cycles traces no AO ray there). Coverage is capped
     * at 1 per pixel: where two surfaces meet (a box on the floor) both fall into the front
     * layer, and uncapped they hid twice (measured: cornell_ao 7.3% -> 3.7%, interior_ao
     * 5.0% -> 3.8%); except for the excess of the front layer's plane, the pieces of one
     * surface (gaps between splats read open: a room's corner 0.03-0.045 too open; with it
     * 0.005-0.02, cornell_ao 2.27% -> 1.69%). */
    for (int q = 0; q < PART_PIX; ++q) {
        const int p = PART_FIRST(rc) + q; /* pixel_weight's index */
        if (masked && dot(vload3(p, pixel_weight + 2 * NPIX), g) <= 0.0f)
            continue;
        float fc = CUBE_GET(rc->front_cov, q);
        float cover = fc + fmin(CUBE_GET(rc->back_cov, q), fmax(0.0f, 1.0f - fc));
        /* The front plane's own coverage past 1 still counts (the pixel may read below 0):
         * one surface's squares overlap in some pixels and leave gaps in their neighbours,
         * and its overlaps make up for its gaps. */
        cover = fmin(cover, 1.0f) + fmax(0.0f, rc->front_plane_cov[q] - 1.0f);
        e += (float3)((1.0f - cover) * pixel_weight[p]);
    }
#else
    for (int q = 0; q < PART_PIX; ++q) {
        const int p = PART_FIRST(rc) + q; /* pixel_weight's index */
        float fc = CUBE_GET(rc->front_cov, q);
        float bc = CUBE_GET(rc->back_cov, q);
        if (fc <= 0.0f && bc <= 0.0f)
            continue;
        if (masked && dot(vload3(p, pixel_weight + 2 * NPIX), g) <= 0.0f)
            continue;
        float3 f = (float3)(CUBE_GET(rc->front_rgb, 3 * q), CUBE_GET(rc->front_rgb, 3 * q + 1),
                            CUBE_GET(rc->front_rgb, 3 * q + 2));
        float3 b = (float3)(CUBE_GET(rc->back_rgb, 3 * q), CUBE_GET(rc->back_rgb, 3 * q + 1),
                            CUBE_GET(rc->back_rgb, 3 * q + 2));
#if CLAMP_FRONT
        if (fc > 1.0f) {
            f /= fc;
            fc = 1.0f;
        }
#endif
        /* The back layer fills what the front leaves uncovered, additively: pieces of one
         * surface that fell into different depth layers still add up to full coverage. */
        float back_visible = fmin(bc, fmax(0.0f, 1.0f - fc));
        if (bc > 0.0f)
            f += b * (back_visible / bc);
        e += f * pixel_weight[p];
    }
#endif
    return e;
}

inline int face_pixel(int face, int i, int j)
{
    return face == 0 ? i + RES * j : RES * RES + (face - 1) * RES * HALF_RES + i + RES * j;
}

/* Component of local direction u along the face axis; (a, b) its face coordinates. */
inline float face_coords(int face, float3 u, float *a, float *b)
{
    float m;
    if (face == 0) { m = u.z; *a = u.x; *b = u.y; }
    else if (face == 1) { m = u.x; *a = u.y; *b = u.z; }
    else if (face == 2) { m = -u.x; *a = u.y; *b = u.z; }
    else if (face == 3) { m = u.y; *a = u.x; *b = u.z; }
    else { m = -u.y; *a = u.x; *b = u.z; }
    if (m > 0.0f) {
        *a /= m;
        *b /= m;
    }
    return m;
}

/* Unnormalized local direction through face point (a, b). */
inline float3 face_direction(int face, float a, float b)
{
    if (face == 0) return (float3)(a, b, 1.0f);
    if (face == 1) return (float3)(1.0f, a, b);
    if (face == 2) return (float3)(-1.0f, a, b);
    if (face == 3) return (float3)(a, 1.0f, b);
    return (float3)(a, -1.0f, b);
}

/* The pixel (of the whole cube) holding local direction u (u.z >= 0). */
inline int pixel_of_direction(float3 u)
{
    const float ax = fabs(u.x), ay = fabs(u.y);
    const int face = u.z >= ax && u.z >= ay ? 0 : ax >= ay ? (u.x > 0.0f ? 1 : 2)
                                                           : (u.y > 0.0f ? 3 : 4);
    float a, b;
    face_coords(face, u, &a, &b);
    const float bmin = face == 0 ? -1.0f : 0.0f;
    const int i = clamp((int)floor((a + 1.0f) / PIX_D), 0, RES - 1);
    const int j = clamp((int)floor((b - bmin) / PIX_D), 0, (face == 0 ? RES : HALF_RES) - 1);
    return face_pixel(face, i, j);
}

/* A cluster seen in local direction u, its box centered box_c (world, relative to the receiver)
 * with half extents box_he, against the plane of a front layer that fills the pixel there:
 * 0 no such plane or the center in front of it, 1 the center behind it, 2 the whole box behind
 * it (the traversal's OPEN_BEHIND, gather.cl open_if_behind). */
inline int raster_behind_front(const RASTER_SPACE raster_cube *rc, float3 u, float3 box_c,
                               float3 box_he)
{
    int p = pixel_of_direction(u) - PART_FIRST(rc);
    if ((uint)p >= (uint)PART_PIX)
        return 0;
    if (!raster_front_fills(rc, p))
        return 0;
    float4 fp = vload4(p, rc->front_plane);
    float3 n = (float3)(fp.x, fp.y, fp.z);
    float behind = dot(n, box_c) - fp.w * (1.0f + PLANE_TOL);
    if (behind <= 0.0f)
        return 0;
    return behind > dot(fabs(n), box_he) ? 2 : 1;
}

inline float overlap1(float lo0, float hi0, float lo1, float hi1)
{
    return fmax(0.0f, fmin(hi0, hi1) - fmax(lo0, lo1));
}

/* A primitive of solid angle omega seen in local direction u (unit), drawn as a square of that
 * solid angle on each face it reaches. Coverage of a pixel = the solid angle the square puts in it
 * over the pixel's solid angle, where the square's solid angle is shared among faces in proportion
 * to its area on each (whole faces, so the part below the horizon is dropped, not moved): the
 * coverages of one splat integrate to omega exactly, at face edges and corners too. */
/* Depth of a splat in pixel direction dir: on the splat's plane (unit normal pn, local frame,
 * through the center u * z) when it has one (pn != 0), kept within `reach` of z; else z. A flat
 * cluster or surfel seen at a grazing angle spans a long depth range, and one depth with that
 * range as its extent would chain the pieces of a floor into one layer that swallows whatever
 * stands behind a wall on it; on its plane each pixel gets the depth the surface has there. */
inline float splat_depth(float3 dir, float3 u, float z, float3 pn, float reach)
{
    float dn = dot(dir, pn);
    if (fabs(dn) < 1e-6f)
        return pn.x == 0.0f && pn.y == 0.0f && pn.z == 0.0f ? z : z + reach;
    return clamp(z * dot(u, pn) / dn, z - reach, z + reach);
}

inline void splat_square(RASTER_SPACE raster_cube *rc, float3 u, float omega, float3 col, float z,
                         float extent, float3 pn, float reach, float4 plane, float3 box_c,
                         float3 box_he, bool facing, __constant const float *pixel_solid_angle)
{
    const bool planar = pn.x != 0.0f || pn.y != 0.0f || pn.z != 0.0f;
    float fa[5], fb[5], fh[5], fs[5], share = 0.0f;
#if RECT_SPLATS
    float3 pperp = pn - dot(pn, u) * u;
    const float pl = length(pperp);
    const float cc = fmax(fabs(dot(u, pn)), RECT_MIN);
    const bool rect = planar && pl > 1e-4f;
    pperp = rect ? pperp / pl : pperp;
#endif
    for (int face = 0; face < 5; ++face) {
        float a, b;
        float m = face_coords(face, u, &a, &b);
        fh[face] = 0.0f;
        /* Beyond twice the face extent the square's share belongs to the other faces. */
        if (m <= 0.0f || fabs(a) > 2.0f || fabs(b) > 2.0f)
            continue;
        float j = 1.0f + a * a + b * b;
        float h = 0.5f * sqrt(omega * j * sqrt(j));
        float sa = 1.0f;
#if RECT_SPLATS
        if (rect) {
            float dm, d1, d2;
            if (face == 0) { dm = pperp.z; d1 = pperp.x; d2 = pperp.y; }
            else if (face == 1) { dm = pperp.x; d1 = pperp.y; d2 = pperp.z; }
            else if (face == 2) { dm = -pperp.x; d1 = pperp.y; d2 = pperp.z; }
            else if (face == 3) { dm = pperp.y; d1 = pperp.x; d2 = pperp.z; }
            else { dm = -pperp.y; d1 = pperp.x; d2 = pperp.z; }
            float da = d1 - a * dm, db = d2 - b * dm;
            float dl = da * da + db * db;
            if (dl > 1e-12f) {
                float va = cc * cc * da * da + db * db, vb = cc * cc * db * db + da * da;
                sa = clamp(sqrt(sqrt(va / vb)), 1.0f / RECT_MAX, RECT_MAX);
            }
        }
#endif
        fa[face] = a;
        fb[face] = b;
        fh[face] = h;
        fs[face] = sa;
        float ha = h * sa, hb = h / sa;
        share += overlap1(a - ha, a + ha, -1.0f, 1.0f) * overlap1(b - hb, b + hb, -1.0f, 1.0f) /
                 (4.0f * h * h);
    }
    if (!(share > 0.0f))
        return;
    for (int face = 0; face < 5; ++face) {
        float h = fh[face];
        if (h <= 0.0f)
            continue;
        float a = fa[face], b = fb[face];
        const float ha = h * fs[face], hb = h / fs[face];
        int pj0, pj1;
        if (!part_rows(rc, face, &pj0, &pj1))
            continue;
        float scale = omega / (4.0f * h * h * share);
        float bmin = face == 0 ? -1.0f : 0.0f;
        int i0 = max(0, (int)floor((a - ha + 1.0f) / PIX_D));
        int i1 = min(RES - 1, (int)floor((a + ha + 1.0f) / PIX_D));
        int j0 = max(pj0, (int)floor((b - hb - bmin) / PIX_D));
        int j1 = min(pj1, (int)floor((b + hb - bmin) / PIX_D));
        for (int jj = j0; jj <= j1; ++jj) {
            float ob = overlap1(b - hb, b + hb, bmin + jj * PIX_D, bmin + (jj + 1) * PIX_D);
            for (int ii = i0; ii <= i1; ++ii) {
                float oa = overlap1(a - ha, a + ha, -1.0f + ii * PIX_D, -1.0f + (ii + 1) * PIX_D);
                int p = face_pixel(face, ii, jj);
                float zp = z;
                if (planar)
                    zp = splat_depth(normalize(face_direction(face, -1.0f + (ii + 0.5f) * PIX_D,
                                                              bmin + (jj + 0.5f) * PIX_D)),
                                     u, z, pn, reach);
                raster_add(rc, p, oa * ob * scale / pixel_solid_angle[p], col, zp, extent,
                           plane, box_c, box_he, facing);
            }
        }
    }
}

/* Parameter t along the ray ws (from the receiver, the origin; the hit is ws * t) to a near
 * primitive, or 0 for a miss: a disk (center p, unit normal v1, radius r) or a triangle
 * (corner p, edges v1, v2; Moller-Trumbore). */
inline float exact_hit(bool is_triangle, float3 ws, float3 p, float3 v1, float3 v2, float r)
{
    if (!is_triangle) {
        float wn = dot(ws, v1);
        if (wn == 0.0f)
            return 0.0f;
        float t = dot(p, v1) / wn;
        float3 q = ws * t - p;
        return t > 0.0f && dot(q, q) <= r * r ? t : 0.0f;
    }
    float3 pv = cross(ws, v2);
    float det = dot(v1, pv);
    if (fabs(det) < 1e-20f)
        return 0.0f;
    float inv = 1.0f / det;
    float3 tv = -p;
    float u = dot(tv, pv) * inv;
    if (u < 0.0f || u > 1.0f)
        return 0.0f;
    float3 qv = cross(tv, v1);
    float v = dot(ws, qv) * inv;
    if (v < 0.0f || u + v > 1.0f)
        return 0.0f;
    float t = dot(v2, qv) * inv;
    return t > 0.0f ? t : 0.0f;
}

/* A near primitive drawn exactly (local frame, relative to the receiver): SUBS x SUBS rays per
 * pixel inside its bounding cone, coverage = the fraction that hit, depth = their mean distance.
 * - A triangle piece (corner p, edges v1, v2): pieces of one surface tile it without gaps or
 *   overlaps, so up close nothing leaks between them.
 * - A disk (center p, unit normal v1, radius r), for surfels that merge several triangles:
 *   disks of a surface overlap and leave gaps, and up close the gaps would let light through,
 *   so each is drawn DISK_SPREAD times wider at 1 / DISK_SPREAD^2 the coverage (same solid
 *   angle, evenly covered surface). */
/* pixel_dir: the NPIX unit directions of the pixel centers (local frame; pixel_weight's last
 * third) for the cone test. Subsample rays are not normalized: hits do not depend on a ray's
 * length, and a hit's distance is its parameter times that length. */
inline void splat_exact(RASTER_SPACE raster_cube *rc,
                        bool is_triangle, float3 p, float3 v1, float3 v2,
                        float r, float3 col, bool facing, __constant const float *pixel_dir)
{
    float3 c = p;
    float reach = r * DISK_SPREAD, weight = 1.0f / (SUBS * SUBS * DISK_SPREAD * DISK_SPREAD);
    if (is_triangle) {
        c = p + (v1 + v2) * (1.0f / 3.0f);
        reach = sqrt(fmax(dot(p - c, p - c), fmax(dot(p + v1 - c, p + v1 - c),
                                                  dot(p + v2 - c, p + v2 - c))));
        weight = 1.0f / (SUBS * SUBS);
    }
    float rr = reach; /* disk radius used by the hit test */
    float d = length(c);
    float3 chat = c / d;
    float alpha = d > reach ? asin(reach / d) : M_PI_F;
    float cos_limit = cos(fmin(alpha + 1.5f / RES, M_PI_F));
    for (int face = 0; face < 5; ++face) {
        int pj0, pj1;
        if (!part_rows(rc, face, &pj0, &pj1))
            continue;
        float bmin = face == 0 ? -1.0f : 0.0f;
        for (int jj = pj0; jj <= pj1; ++jj) {
            for (int ii = 0; ii < RES; ++ii) {
                const int pix = face_pixel(face, ii, jj);
                float a0 = -1.0f + ii * PIX_D, b0 = bmin + jj * PIX_D;
                if (dot(vload3(pix, pixel_dir), chat) < cos_limit)
                    continue;
                int hits = 0;
                float zsum = 0.0f;
                for (int sj = 0; sj < SUBS; ++sj) {
                    for (int si = 0; si < SUBS; ++si) {
                        float3 ws = face_direction(face, a0 + (si + 0.5f) * PIX_D / SUBS,
                                                   b0 + (sj + 0.5f) * PIX_D / SUBS);
                        float t = exact_hit(is_triangle, ws, p, v1, v2, rr);
                        if (t > 0.0f) {
                            ++hits;
                            zsum += t * length(ws);
                        }
                    }
                }
                if (hits)
                    raster_add(rc, pix, hits * weight, col, zsum / hits,
                               0.0f, (float4)(0.0f), (float3)(0.0f), (float3)(-1.0f), facing);
            }
        }
    }
}

#endif
