"""GPU record layouts, defined once as numpy dtypes (kernels/records.h mirrors them).

A test builds a tiny kernel that writes `sizeof` and `offsetof` of the C structs and compares
them with these dtypes, so the two cannot drift apart.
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
])
"""One cluster-tree node: bounds of its disks, area-weighted center, left child (the right one
follows; -1 for a leaf), its surfel range in tree order, the SH of its projected area and its
area vector sum_i A_i n_i (the dominant lobe, drawn exactly: see sh.py). The power terms
(POWER_TERMS floats per RGB channel per node) live in a separate array because they change every
bounce while these records do not."""

POWER_TERMS = SH_COEFFS + 3
"""Per RGB channel: 9 SH coefficients of emitted power, then its power vector sum B A n."""

C_STRUCTS = {"pbgi_surfel": SURFEL_DTYPE, "pbgi_node": NODE_DTYPE}


def record_defines() -> dict[str, int]:
    """The -D options that give the kernels the flag bits defined here."""
    return {"PBGI_SURFEL_TRIANGLE": SURFEL_TRIANGLE, "PBGI_SURFEL_TWO_SIDED": SURFEL_TWO_SIDED}
