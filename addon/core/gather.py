"""The gather: indirect (or emitted) light arriving at shading points from the cluster tree.

How it works
------------
Each receiver renders the tree into a small raster cube aligned with its tangent frame (top
face plus four half side faces, `3 * res^2` pixels), then integrates
E = sum_p L_p * W_p, where W_p is the exact cosine-weighted solid angle of pixel p
(closed-form rectangle integrals below; they sum to pi over the hemisphere, and the plain
solid angles to 2 pi). The traversal and the compositing are in `kernels/gather.cl` and
`kernels/raster.h`; `gather_reference.py` is their numpy twin.

Receivers run in batches (a launch argument, never a recompile) so the caller can cancel and
see progress between them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .cl_runtime import Runtime, cl
from .cluster_tree import ClusterTree
from .errors import BakeCancelled, DeviceError

ERROR_STACK_OVERFLOW = 1


def _top_cos_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of 1 / (1 + a^2 + b^2)^2 (cosine-weighted solid angle, top face)."""
    sa, sb = np.sqrt(1 + a * a), np.sqrt(1 + b * b)
    return 0.5 * (a / sa * np.arctan(b / sa) + b / sb * np.arctan(a / sb))


def _side_cos_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of b / (1 + a^2 + b^2)^2 (cosine-weighted solid angle, side face)."""
    sb = np.sqrt(1 + b * b)
    return -np.arctan(a / sb) / (2 * sb)


def _solid_angle_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Antiderivative of 1 / (1 + a^2 + b^2)^(3/2) (solid angle on any face)."""
    return np.arctan(a * b / np.sqrt(1 + a * a + b * b))


def _rect(fn, a0, a1, b0, b1):
    return fn(a1, b1) - fn(a0, b1) - fn(a1, b0) + fn(a0, b0)


def pixel_bounds(res: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel in kernel order: face, a0, a1, b0, b1 (float64 arrays of length 3 res^2)."""
    if res % 2:
        raise ValueError(f"res: must be even, got {res}")
    d = 2.0 / res
    faces, a0, b0 = [], [], []
    for face in range(5):
        rows = res if face == 0 else res // 2
        bmin = -1.0 if face == 0 else 0.0
        j, i = np.meshgrid(np.arange(rows), np.arange(res), indexing="ij")
        faces.append(np.full(i.size, face))
        a0.append(-1.0 + i.reshape(-1) * d)
        b0.append(bmin + j.reshape(-1) * d)
    face = np.concatenate(faces)
    a0, b0 = np.concatenate(a0), np.concatenate(b0)
    return face, a0, a0 + d, b0, b0 + d


def pixel_weights(res: int) -> np.ndarray:
    """Exact cosine-weighted solid angle of each raster-cube pixel, float64 (3 res^2,)."""
    face, a0, a1, b0, b1 = pixel_bounds(res)
    top = _rect(_top_cos_integral, a0, a1, b0, b1)
    side = _rect(_side_cos_integral, a0, a1, b0, b1)
    return np.where(face == 0, top, side)


def pixel_solid_angles(res: int) -> np.ndarray:
    """Exact solid angle of each raster-cube pixel, float64 (3 res^2,)."""
    _, a0, a1, b0, b1 = pixel_bounds(res)
    return _rect(_solid_angle_integral, a0, a1, b0, b1)


class Gatherer:
    """Gathers at arbitrary points against one `ClusterTree` on one device.

    The tree's geometry is uploaded once; `gather()` takes new surfel radiances each call
    (one per bounce) and recomputes the node power sums.
    """

    def __init__(self, rt: Runtime, tree: ClusterTree, *, res: int = 8,
                 max_solid_angle: float = 0.03, offset: float = 1e-4,
                 batch_size: int = 8192, local_size: int = 8,
                 stack_size: int | None = None, completeness_test: bool = False):
        self.rt = rt
        self.tree = tree
        self.res = int(res)
        self.max_solid_angle = float(max_solid_angle)
        self.offset = float(offset)
        self.batch_size = int(batch_size)
        self.local_size = int(local_size)
        # Two entries per level suffice for the depth-first stack of a binary tree.
        self.stack_size = int(stack_size or max(16, 2 * tree.depth + 4))
        defines = {"RES": self.res, "STACK_SIZE": self.stack_size}
        if completeness_test:  # kernel test mode: sum of reached areas instead of light
            defines["PBGI_COMPLETENESS"] = 1
        self.kernel = rt.kernel("gather.cl", "gather", defines)
        self.nodes_buf = rt.to_device(tree.nodes)
        self.surfels_buf = rt.to_device(tree.surfels)
        self.weights_buf = rt.to_device(np.concatenate(
            [pixel_weights(self.res), pixel_solid_angles(self.res)]).astype(np.float32))

    def gather(self, position: np.ndarray, normal: np.ndarray, surfel_radiance: np.ndarray, *,
               cancel: Callable[[], bool] | None = None,
               progress: Callable[[float], None] | None = None) -> np.ndarray:
        """E / pi at each point (float32 (N, 3)) from surfels of radiance `surfel_radiance`.

        `position`, `normal`: float (N, 3) world space; `surfel_radiance`: float (S, 3) in
        surfel order (the tree permutes it).
        """
        rt = self.rt
        n = int(position.shape[0])
        out = np.zeros((n, 3), np.float32)
        if n == 0:
            return out
        power = self.tree.node_power(surfel_radiance)
        radiance_tree = np.ascontiguousarray(
            np.asarray(surfel_radiance, np.float32)[self.tree.surfel_order])
        power_buf = rt.to_device(power)
        radiance_buf = rt.to_device(radiance_tree)
        pos_buf = rt.to_device(np.asarray(position, np.float32))
        nrm_buf = rt.to_device(np.asarray(normal, np.float32))
        error = np.zeros(1, np.int32)
        error_buf = rt.to_device(error)
        out_buf = rt.empty(self.batch_size * 3 * 4)
        done = 0
        while done < n:
            if cancel is not None and cancel():
                raise BakeCancelled("Bake cancelled")
            count = min(self.batch_size, n - done)
            global_size = -(-count // self.local_size) * self.local_size
            try:
                self.kernel(rt.queue, (global_size,), (self.local_size,), np.int32(done),
                            np.int32(count), pos_buf, nrm_buf, self.nodes_buf, power_buf,
                            self.surfels_buf, radiance_buf,
                            self.weights_buf, np.float32(self.max_solid_angle),
                            np.float32(self.offset), out_buf, error_buf)
                batch = np.empty((count, 3), np.float32)
                cl.enqueue_copy(rt.queue, batch, out_buf)
            except cl.Error as exc:
                raise DeviceError(f"Gather kernel failed on {rt.info.label}: {exc}") from exc
            out[done:done + count] = batch
            done += count
            if progress is not None:
                progress(done / n)
        cl.enqueue_copy(rt.queue, error, error_buf)
        if error[0] & ERROR_STACK_OVERFLOW:
            raise DeviceError(f"Gather traversal stack overflowed ({self.stack_size} entries)")
        return out
