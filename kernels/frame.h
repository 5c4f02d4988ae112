/* The tangent frame of a unit normal, shared by every kernel; addon/core/frame.py is its numpy
 * twin (tests/cl/test_frame.py compares them, signed zeros included). */
#ifndef PBGI_FRAME_H
#define PBGI_FRAME_H

/* Orthonormal (t, b) completing unit n into a right-handed frame (Duff et al. 2017, "Building
 * an Orthonormal Basis, Revisited"). The branch is on n.z >= 0, so n.z = -0.0 takes the +z
 * side (copysign would take the -z side: two copies of this once disagreed there). */
inline void pbgi_tangent_frame(float3 n, float3 *t, float3 *b)
{
    const float s = n.z >= 0.0f ? 1.0f : -1.0f;
    const float a = -1.0f / (s + n.z);
    const float c = n.x * n.y * a;
    *t = (float3)(1.0f + s * n.x * n.x * a, s * c, -s * n.x);
    *b = (float3)(c, s + n.y * n.y * a, -n.y);
}

#endif
