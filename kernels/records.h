/* GPU record layouts. Mirrors addon/core/records.py (a test checks sizeof and offsetof); the
 * sizes, flags and error bits come from there as -D options (records.record_defines). */
#ifndef PBGI_RECORDS_H
#define PBGI_RECORDS_H

#ifndef PBGI_SH_COEFFS
#error "build with addon/core/records.py's record_defines() (Runtime.build_options)"
#endif

typedef struct {
    float position[3];
    float radius;
    float normal[3];
    float area;
    float v0[3];     /* the triangle piece (flags & PBGI_SURFEL_TRIANGLE): v0, v0 + e1, v0 + e2 */
    int flags;       /* PBGI_SURFEL_TRIANGLE | PBGI_SURFEL_TWO_SIDED (records.py) */
    float e1[3];
    float e2[3];
} pbgi_surfel;

typedef struct {
    float lo[3];
    float hi[3];
    float center[3];
    int first_child;   /* left child; the right child is first_child + 1; -1 = leaf */
    int surfel_begin;  /* first surfel in tree order */
    int surfel_count;
    float sh_area[PBGI_SH_COEFFS];
    float area_vector[3]; /* sum of A_i n_i: the dominant lobe, evaluated exactly */
    int flags;            /* PBGI_NODE_SEPARATED (records.py) */
} pbgi_node;

/* node power: per node, per RGB channel, PBGI_POWER_TERMS floats: 9 SH coefficients then the
 * power vector. */

#endif
