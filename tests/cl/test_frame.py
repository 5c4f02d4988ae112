"""kernels/frame.h against its numpy twin (addon/core/frame.py): one tangent frame for the
gather and the direct light, equal on the device and in numpy, signed zeros included."""

from __future__ import annotations

import numpy as np

from addon.core.cl_runtime import expand_includes
from addon.core.frame import tangent_frame


def test_kernel_frame_matches_the_twin(runtime):
    import pyopencl as cl

    rng = np.random.default_rng(11)
    n = rng.normal(size=(256, 3))
    n = np.concatenate([n, [[1, 0, 0], [1, 0, -0.0], [0, 1, -0.0], [0, 0, 1], [0, 0, -1],
                            [0.6, 0, -0.8], [-0.0, -0.0, -1.0]]])
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    n[-6, 2] = np.float32(-0.0)  # normalization keeps the sign of zero; make sure
    src = ('#include "frame.h"\n'
           "__kernel void frames(__global const float *n, __global float *out) {\n"
           "  int i = get_global_id(0); float3 t, b;\n"
           "  pbgi_tangent_frame(vload3(i, n), &t, &b);\n"
           "  vstore3(t, 2 * i, out); vstore3(b, 2 * i + 1, out); }")
    prg = cl.Program(runtime.context, expand_includes(src)).build(
        options=list(runtime.build_options({})))
    out = np.empty((n.shape[0], 2, 3), np.float32)
    d_n = runtime.to_device(n)
    d_out = runtime.empty(out.nbytes)
    prg.frames(runtime.queue, (n.shape[0],), None, d_n, d_out)
    runtime.read_into(out, d_out)
    t, b = tangent_frame(n)
    np.testing.assert_allclose(out[:, 0], t, atol=2e-6)
    np.testing.assert_allclose(out[:, 1], b, atol=2e-6)
    # A right-handed orthonormal frame (t, b, n), also at n.z = -0.0 and at the poles.
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, b), 0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, n), 0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1, atol=1e-6)
    np.testing.assert_allclose(np.cross(t, b), n, atol=2e-6)
    assert np.all(np.isfinite(out))
