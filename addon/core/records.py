"""GPU record layouts, flags and sizes the kernels see, defined once here.

The dtypes are mirrored by the structs of kernels/records.h: a test builds a tiny kernel that
writes `sizeof` and `offsetof` of the C structs and compares them with these dtypes, so the
two cannot drift apart. The flags, error bits and sizes reach the kernels as -D options
(`record_defines`, added to every build by `Runtime.build_options`); the kernels define none
of them themselves.
"""

from __future__ import annotations

import numpy as np

SH_COEFFS = 9  # band 0..2 real spherical harmonics (kernels/sh.h)

SURFEL_DTYPE = np.dtype([
    ("position", np.float32, 3),
    ("radius", np.float32),
    ("normal", np.float32, 3),
    ("area", np.float32),
    ("v0", np.float32, 3),
    ("flags", np.int32),
    ("e1", np.float32, 3),
    ("e2", np.float32, 3),
])
"""One surfel in tree order: world position, disk radius, unit normal, area, `flags`; and, when
it is a piece of one triangle (SURFEL_TRIANGLE), that piece (v0, v0 + e1, v0 + e2), which the
gather draws exactly up close instead of the disk (disks leave gaps at a surface's edges)."""

SURFEL_TRIANGLE = 1
"""`flags` bit: the surfel is one triangle piece (v0, e1, e2 are set)."""
SURFEL_TWO_SIDED = 2
"""`flags` bit: one of an emissive surfel and its backward twin (surfels.with_back_emission);
seen from behind it draws nothing, because its twin, facing the other way, draws that side."""

NODE_DTYPE = np.dtype([
    ("lo", np.float32, 3),
    ("hi", np.float32, 3),
    ("center", np.float32, 3),
    ("first_child", np.int32),
    ("surfel_begin", np.int32),
    ("surfel_count", np.int32),
    ("sh_area", np.float32, SH_COEFFS),
    ("area_vector", np.float32, 3),
    ("flags", np.int32),
])
"""One cluster-tree node: bounds of its disks, area-weighted center, left child (the right one
follows; -1 for a leaf), its surfel range in tree order, the SH of its projected area, its
area vector sum_i A_i n_i (the dominant lobe, drawn exactly: see sh.py) and its `flags`
(NODE_SEPARATED, NODE_CLUTTERED). The power terms
(POWER_TERMS floats per RGB channel per node) live in a separate array because they change every
bounce while these records do not."""

NODE_SEPARATED = 1
"""Node `flags` bit: an occluder separates parts of the node (a floor's cluster under a wall
standing on it, occluded_clusters.py); the gather opens it instead of splatting it whole."""
NODE_CLUTTERED = 2
"""Node `flags` bit: objects stand on the node's flat surface, or it holds such a node (boxes
on a floor, occluded_clusters.py); the gather splats it only when its bounding sphere is
smaller (CLUTTERED_SPHERE_FACTOR): one splat would show the floor the objects hide."""

POWER_TERMS = SH_COEFFS + 3
"""Per RGB channel: 9 SH coefficients of emitted power, then its power vector sum B A n."""
POWER_FLOATS = 3 * POWER_TERMS
"""Floats of node power per node (3 channels)."""

GATHER_ERROR_STACK_OVERFLOW = 1
"""Gather error-flag bit: a receiver's traversal stack overflowed."""
GATHER_ERROR_PENDING_OVERFLOW = 2
"""Gather error-flag bit: a receiver's pending-node list (chunked traversals) overflowed."""
BVH_ERROR_STACK = 1
"""Shadow-ray error-flag bit: the BVH traversal stack overflowed (kernels/bvh.h)."""

COUNTER_NAMES = ("nodes_visited", "far_splats", "mid_splats", "near_splats", "chunks_loaded",
                 "group_union_bits")
"""Per-receiver gather counters (PBGI_COUNTERS builds), in the kernels' order."""
UNION_BITS = 65536
"""Bits of a work-group's visited-node map (counters): exact below this many nodes."""

# The shadow-ray BVH's node (`kernels/bvh.h` BvhNode; tests/cl/test_bvh.py checks it).
BVH_NODE_DTYPE = np.dtype(
    [
        ("lo", np.float32, (3,)),   # box minimum corner
        ("first", np.int32),        # inner: index of the left child (right = first + 1);
                                    # leaf: index of the first triangle in tree order
        ("hi", np.float32, (3,)),   # box maximum corner
        ("count", np.int32),        # leaf: number of triangles (>= 1); inner: 0
    ],
    align=False,
)
assert BVH_NODE_DTYPE.itemsize == 32

# One lamp for the direct-light kernel (`LightRecord` in kernels/direct.cl; checked by
# tests/cl/test_direct.py).
LIGHT_RECORD_DTYPE = np.dtype(
    [
        ("position", np.float32, (3,)),
        ("kind", np.int32),
        ("direction", np.float32, (3,)),
        ("radius", np.float32),
        ("axis_u", np.float32, (3,)),
        ("spot_cos_half", np.float32),
        ("axis_v", np.float32, (3,)),
        ("spot_smooth", np.float32),
        ("power", np.float32, (3,)),
        ("sun_half_angle", np.float32),
        ("flags", np.int32),        # LIGHT_FLAG_* bits
    ],
    align=False,
)
assert LIGHT_RECORD_DTYPE.itemsize == 84
LIGHT_FLAG_SPHERE = 1  # point/spot with radius is a sphere (Blender's "Soft Falloff" off)
LIGHT_FLAG_TWO_SIDED = 2  # an area light that shines from both sides (emissive triangles)


C_STRUCTS = {"pbgi_surfel": SURFEL_DTYPE, "pbgi_node": NODE_DTYPE}


def record_defines() -> dict[str, int]:
    """The -D options that give the kernels the flags, error bits and sizes defined here."""
    return {"PBGI_SURFEL_TRIANGLE": SURFEL_TRIANGLE, "PBGI_SURFEL_TWO_SIDED": SURFEL_TWO_SIDED,
            "PBGI_NODE_SEPARATED": NODE_SEPARATED, "PBGI_NODE_CLUTTERED": NODE_CLUTTERED,
            "PBGI_SH_COEFFS": SH_COEFFS, "PBGI_POWER_TERMS": POWER_TERMS,
            "PBGI_ERROR_STACK_OVERFLOW": GATHER_ERROR_STACK_OVERFLOW,
            "PBGI_ERROR_PENDING_OVERFLOW": GATHER_ERROR_PENDING_OVERFLOW,
            "PBGI_ERROR_BVH_STACK": BVH_ERROR_STACK, "PBGI_COUNTERS_COUNT": len(COUNTER_NAMES),
            "PBGI_LIGHT_FLAG_SPHERE": LIGHT_FLAG_SPHERE,
            "PBGI_LIGHT_FLAG_TWO_SIDED": LIGHT_FLAG_TWO_SIDED,
            "PBGI_UNION_WORDS": UNION_BITS // 32}


def receiver_normals(normal: np.ndarray, geometric_normal: np.ndarray | None) -> np.ndarray:
    """The kernels' `receiver_normal` rows: shading normal, then geometric normal (the shading
    normal again when None), per receiver. float32 (N, 6)."""
    n = np.asarray(normal, np.float32).reshape(-1, 3)
    g = n if geometric_normal is None else np.asarray(geometric_normal, np.float32)
    return np.ascontiguousarray(np.concatenate([n, g.reshape(-1, 3)], axis=1))


def group_union(bits_set: np.ndarray) -> np.ndarray:
    """Visited-node union per work-group from its bitmap's set bits (linear counting)."""
    frac = np.minimum(np.asarray(bits_set, np.float64) / UNION_BITS, 1 - 1e-9)
    return -UNION_BITS * np.log1p(-frac)
