/* The image target's texels on the device: UV rasterization, texel receivers, margin.
 *
 * addon/core/texels_device.py drives these kernels; addon/core/texels.py holds their numpy
 * twins (rasterize_uv, texel_receivers, extend_margin), which define the results: the device
 * reproduces them texel for texel.
 *
 * Rasterization. The host places each UV triangle on the texel grid (texels.texel_boxes: its
 * box and float32 edge coefficients in the box's frame, exactly the numbers the twin tests)
 * and sorts the triangles with a box into the twin's test order (texels.box_order); a
 * triangle's position in that order is its rank. One work-item tests TEXEL_CHUNK texels of
 * one row of one triangle's box (items are numbered triangle by triangle; `start` holds each
 * rank's first item). The texel tests are the twin's, operation for operation (FP_CONTRACT
 * off: no fused multiply-adds), so every comparison comes out the same:
 *   texel_cover   a center the triangle covers takes the highest rank (atomic_max: the
 *                 twin's "last wins"); centers strictly inside (score > OVERLAP_EPS) are
 *                 counted; a texel only touched (conservative test) records its best score,
 *                 ordered as an int (atomic_max);
 *   texel_border  texels no triangle covers take, among the triangles touching them with the
 *                 best score, the lowest triangle index (atomic_min);
 *   texel_count   per segment of TEXEL_SEGMENT texels: how many got a triangle, and the
 *                 overlaps (each strictly covered center counts its triangles but one);
 *   texel_compact writes the texels of each segment from its offset (host prefix sum), in
 *                 ascending texel order, with the triangle (ones only touched as -1 - index)
 *                 and barycentrics 1 and 2 at the winning position of the box: the last
 *                 covering one (a box wider than the image covers a texel more than once),
 *                 else the first touching one with the best score, as the twin picks them.
 * The image is done in bands of rows (the per-texel buffers of one band fit the device);
 * texel indices are band-relative.
 *
 * Receivers (texel_receivers): per texel, the twin's edge clearance, interpolation of corner
 * positions and normals and choice of the plane that bounds the light, in float32.
 *
 * Margin (margin_ring): one ring of extend_margin per launch: each unfilled texel with a
 * neighbor filled before this ring takes the mean of those neighbors (summed in the twin's
 * neighbor order, in double where the device has it: the twin sums in float64).
 *
 * Options (-D, from addon/core/texels_device.py kernel_defines): TEXEL_CHUNK, TEXEL_SEGMENT,
 * OVERLAP_EPS, TEXEL_NONE, BORDER_NONE, SCORE_NONE, NORMAL_MIN_LENGTH, DIVISION_FLOOR,
 * GEO_SPLIT_COS, FACE_NORMAL_MIN_SQUARED, MARGIN_UNFILLED, TEXEL_DOUBLE.
 */
#if !defined(TEXEL_CHUNK) || !defined(TEXEL_SEGMENT) || !defined(OVERLAP_EPS) || \
    !defined(TEXEL_NONE) || !defined(BORDER_NONE) || !defined(SCORE_NONE) || \
    !defined(NORMAL_MIN_LENGTH) || !defined(DIVISION_FLOOR) || !defined(GEO_SPLIT_COS) || \
    !defined(FACE_NORMAL_MIN_SQUARED) || !defined(MARGIN_UNFILLED) || !defined(TEXEL_DOUBLE)
#error "texels.cl needs its options from addon/core/texels_device.py kernel_defines()"
#endif

#pragma OPENCL FP_CONTRACT OFF

#if TEXEL_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double texel_acc;
#else
typedef float texel_acc;
#endif

/* ---- rasterization ------------------------------------------------------------------ */

/* Barycentric coordinate i at (px, py) in the box frame, as the twin computes it:
 * A_i px + (B_i py + C_i), each operation rounded to float32. `c`: the triangle's 12
 * coefficients, rows A, B, C, reach (texels._edge_coefficients). */
inline float texel_weight(__global const float *c, int i, float px, float py)
{
    float a = c[i] * px;
    float b = c[3 + i] * py;
    b = b + c[6 + i];
    return a + b;
}

/* A float score as an int with the same order (for atomic_max); scores here are finite. */
inline int score_key(float score)
{
    int bits = as_int(score);
    return bits >= 0 ? bits : bits ^ 0x7fffffff;
}

/* The rank whose items hold item `g`: the last r with start[r] <= g (start[ranks] = all). */
inline uint item_rank(__global const ulong *start, uint ranks, ulong g)
{
    uint lo = 0, hi = ranks;
    while (hi - lo > 1) {
        uint mid = lo + (hi - lo) / 2;
        if (start[mid] <= g)
            lo = mid;
        else
            hi = mid;
    }
    return lo;
}

/* One work-item's run of texels: its rank, the box columns [x0, x1), the image column of x0,
 * its triangle's coefficients, the texel centers' y and the band-relative index of the row's
 * first texel. */
typedef struct {
    uint rank;
    int x0, x1, col;
    __global const float *c;
    float py;
    size_t base;
} texel_run;

/* This launch's work-item's run (items first .. end - 1); false when there is no such item or
 * its row lies outside the band. */
inline bool item_texels(__global const ulong *start, uint ranks, ulong first, ulong end,
                        __global const int4 *box, __global const float *coef, int size,
                        int band_lo, int band_rows, texel_run *it)
{
    const ulong g = first + get_global_id(0);
    if (g >= end)
        return false;
    uint r = item_rank(start, ranks, g);
    int4 b = box[r]; /* image column and row of the box's corner, width, height */
    int chunks = (b.z + TEXEL_CHUNK - 1) / TEXEL_CHUNK;
    ulong item = g - start[r];
    const int y = (int)(item / (ulong)chunks);
    it->rank = r;
    it->x0 = (int)(item % (ulong)chunks) * TEXEL_CHUNK;
    it->x1 = min(it->x0 + TEXEL_CHUNK, b.z);
    it->col = (b.x + it->x0) % size;
    const int row = (b.y + y) % size - band_lo;
    it->c = coef + 12 * (size_t)r;
    it->py = (float)y + 0.5f;
    it->base = (size_t)row * (size_t)size;
    return row >= 0 && row < band_rows;
}

/* The center test of texel center (px, py) against one triangle's coefficients c: the least of
 * its three edge weights (>= 0: the center is covered); *touched: every edge weight within the
 * edge's reach (the conservative test: the texel's square meets the triangle). */
inline float texel_score(__global const float *c, float px, float py, bool *touched)
{
    const float w0 = texel_weight(c, 0, px, py);
    const float w1 = texel_weight(c, 1, px, py);
    const float w2 = texel_weight(c, 2, px, py);
    *touched = w0 >= -c[9] && w1 >= -c[10] && w2 >= -c[11];
    return fmin(fmin(w0, w1), w2);
}

__kernel void texel_cover(__global const ulong *start, uint ranks, ulong first, ulong end,
                          __global const int4 *box, __global const float *coef, int size,
                          int band_lo, int band_rows, __global int *owner,
                          __global uint *strict, __global int *best)
{
    texel_run it;
    if (!item_texels(start, ranks, first, end, box, coef, size, band_lo, band_rows, &it))
        return;
    for (int x = it.x0; x < it.x1; ++x) {
        bool touched;
        const float score = texel_score(it.c, (float)x + 0.5f, it.py, &touched);
        size_t t = it.base + (size_t)it.col;
        if (score >= 0.0f) {
            atomic_max(owner + t, (int)it.rank);
            if (score > OVERLAP_EPS)
                atomic_inc(strict + t);
        } else if (touched) {
            atomic_max(best + t, score_key(score));
        }
        if (++it.col == size)
            it.col = 0;
    }
}

__kernel void texel_border(__global const ulong *start, uint ranks, ulong first, ulong end,
                           __global const int4 *box, __global const float *coef,
                           __global const int *triangle_of_rank, int size, int band_lo,
                           int band_rows, __global const int *owner, __global const int *best,
                           __global int *border)
{
    texel_run it;
    if (!item_texels(start, ranks, first, end, box, coef, size, band_lo, band_rows, &it))
        return;
    int triangle = triangle_of_rank[it.rank];
    for (int x = it.x0; x < it.x1; ++x) {
        size_t t = it.base + (size_t)it.col;
        if (++it.col == size)
            it.col = 0;
        if (owner[t] != TEXEL_NONE || best[t] == SCORE_NONE)
            continue;
        bool touched;
        const float score = texel_score(it.c, (float)x + 0.5f, it.py, &touched);
        if (score < 0.0f && touched && score_key(score) == best[t])
            atomic_min(border + t, triangle);
    }
}

/* This work-item's segment s of the band's texels: texels [t0, t1); false past the end. */
inline bool segment_texels(uint texels, size_t *s, size_t *t0, size_t *t1)
{
    *s = get_global_id(0);
    *t0 = *s * TEXEL_SEGMENT;
    *t1 = min(*t0 + TEXEL_SEGMENT, (size_t)texels);
    return *t0 < texels;
}

__kernel void texel_count(uint texels, __global const int *owner, __global const int *border,
                          __global const uint *strict, __global uint *count,
                          __global uint *extra)
{
    size_t s, t0, t1;
    if (!segment_texels(texels, &s, &t0, &t1))
        return;
    uint n = 0, over = 0;
    for (size_t t = t0; t < t1; ++t) {
        n += owner[t] != TEXEL_NONE || border[t] != BORDER_NONE;
        over += strict[t] > 1 ? strict[t] - 1 : 0;
    }
    count[s] = n;
    extra[s] = over;
}

/* Barycentrics 1 and 2 of texel (tx, ty) for the triangle of `rank`: at the last box position
 * that covers the texel's center (covered), else at the first touching one whose score is
 * `key` (positions in the twin's order: box row, then column). */
inline float2 texel_resolve(__global const int4 *box, __global const float *coef, uint rank,
                            int size, int tx, int ty, bool covered, int key)
{
    int4 b = box[rank];
    __global const float *c = coef + 12 * (size_t)rank;
    int y0 = ty - b.y, x0 = tx - b.x;
    y0 += y0 < 0 ? size : 0;
    x0 += x0 < 0 ? size : 0;
    /* The box positions on this texel: y0 + k size < height, x0 + k size < width. */
    int ny = y0 < b.w ? (b.w - 1 - y0) / size + 1 : 0;
    int nx = x0 < b.z ? (b.z - 1 - x0) / size + 1 : 0;
    for (int j = 0; j < ny; ++j) {
        float py = (float)(y0 + (covered ? ny - 1 - j : j) * size) + 0.5f;
        for (int i = 0; i < nx; ++i) {
            float px = (float)(x0 + (covered ? nx - 1 - i : i) * size) + 0.5f;
            float w0 = texel_weight(c, 0, px, py);
            float w1 = texel_weight(c, 1, px, py);
            float w2 = texel_weight(c, 2, px, py);
            float score = fmin(fmin(w0, w1), w2);
            bool pick = covered ? score >= 0.0f
                                : score < 0.0f && w0 >= -c[9] && w1 >= -c[10] &&
                                  w2 >= -c[11] && score_key(score) == key;
            if (pick)
                return (float2)(w1, w2);
        }
    }
    return (float2)(0.0f, 0.0f); /* not reached: the texel's own tests found it */
}

__kernel void texel_compact(uint texels, __global const uint *offset,
                            __global const int *owner, __global const int *border,
                            __global const int *best, __global const int4 *box,
                            __global const float *coef, __global const int *triangle_of_rank,
                            __global const int *rank_of_triangle, int size, int band_lo,
                            __global uint *out_texel, __global int *out_triangle,
                            __global float2 *out_bary)
{
    size_t s, t0, t1;
    if (!segment_texels(texels, &s, &t0, &t1))
        return;
    uint k = offset[s];
    for (size_t t = t0; t < t1; ++t) {
        int rank = owner[t];
        int triangle = border[t];
        if (rank == TEXEL_NONE && triangle == BORDER_NONE)
            continue;
        int tx = (int)(t % (size_t)size), ty = band_lo + (int)(t / (size_t)size);
        bool covered = rank != TEXEL_NONE;
        if (covered)
            triangle = triangle_of_rank[rank];
        else
            rank = rank_of_triangle[triangle];
        out_texel[k] = (uint)t;
        out_triangle[k] = covered ? triangle : -1 - triangle;
        out_bary[k] = texel_resolve(box, coef, (uint)rank, size, tx, ty, covered, best[t]);
        ++k;
    }
}

/* ---- receivers ---------------------------------------------------------------------- */

inline float3 load3(__global const float *p, size_t i) { return vload3(i, p); }

__kernel void texel_receivers(uint count, __global const int *triangle,
                              __global const float *bary, __global const float *corner,
                              __global const float *corner_normal,
                              __global const float *geometric, __global const float *altitude,
                              float clearance, __global float *position,
                              __global float *normal, __global float *bound_normal)
{
    size_t r = get_global_id(0);
    if (r >= count)
        return;
    size_t tri = (size_t)triangle[r];
    float w[3] = {bary[3 * r], bary[3 * r + 1], bary[3 * r + 2]};
    if (clearance > 0.0f) { /* texels.edge_clearance */
        float t[3], e[3];
        for (int i = 0; i < 3; ++i) {
            t[i] = fmin(clearance / fmax(altitude[3 * tri + i], DIVISION_FLOOR), 1.0f / 3.0f);
            e[i] = fmax(w[i] - t[i], 0.0f);
        }
        float room = e[0] + e[1];
        room = room + e[2];
        float spent = t[0] + t[1];
        spent = spent + t[2];
        float scale = (1.0f - spent) / fmax(room, DIVISION_FLOOR);
        for (int i = 0; i < 3; ++i) {
            float moved = e[i] * scale;
            w[i] = room > 0.0f ? t[i] + moved : 1.0f / 3.0f;
        }
    }
    float3 p = (float3)(0.0f), n = (float3)(0.0f);
    for (int i = 0; i < 3; ++i) {
        float3 a = w[i] * load3(corner, 3 * tri + i);
        float3 b = w[i] * load3(corner_normal, 3 * tri + i);
        p = p + a;
        n = n + b;
    }
    float3 face = load3(geometric, tri);
    float length = n.x * n.x;
    length = length + n.y * n.y;
    length = sqrt(length + n.z * n.z);
    n = length > NORMAL_MIN_LENGTH ? n / fmax(length, DIVISION_FLOOR) : face;
    /* receivers.geometric_normals: the face's plane where the shading normal leans away. */
    texel_acc along = (texel_acc)n.x * face.x + (texel_acc)n.y * face.y
                      + (texel_acc)n.z * face.z;
    texel_acc face2 = (texel_acc)face.x * face.x + (texel_acc)face.y * face.y
                      + (texel_acc)face.z * face.z;
    bool apart = along < GEO_SPLIT_COS && face2 > FACE_NORMAL_MIN_SQUARED;
    vstore3(p, r, position);
    vstore3(n, r, normal);
    vstore3(apart ? face : n, r, bound_normal);
}

/* ---- margin ------------------------------------------------------------------------- */

__kernel void margin_ring(int height, int width, int channels, int ring,
                          __global float *values, __global int *level,
                          __global int *changed)
{
    size_t t = get_global_id(0);
    if (t >= (size_t)height * (size_t)width || level[t] != MARGIN_UNFILLED)
        return;
    int y = (int)(t / (size_t)width), x = (int)(t % (size_t)width);
    size_t near[8];
    int count = 0;
    for (int dy = -1; dy <= 1; ++dy) { /* texels._NEIGHBORS' order */
        for (int dx = -1; dx <= 1; ++dx) {
            int ny = y + dy, nx = x + dx;
            if ((dy || dx) && ny >= 0 && ny < height && nx >= 0 && nx < width) {
                size_t n = (size_t)ny * (size_t)width + (size_t)nx;
                if (level[n] < ring)
                    near[count++] = n;
            }
        }
    }
    if (count == 0)
        return;
    for (int k = 0; k < channels; ++k) {
        texel_acc total = 0;
        for (int i = 0; i < count; ++i)
            total += (texel_acc)values[near[i] * (size_t)channels + (size_t)k];
        values[t * (size_t)channels + (size_t)k] = (float)(total / (texel_acc)count);
    }
    level[t] = ring;
    *changed = 1;
}
