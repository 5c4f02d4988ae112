"""Direct light at arbitrary points (surfels or receivers), with shadow rays.

How it works
------------
`direct_light` uploads the lights (as `LIGHT_RECORD_DTYPE` rows) and a `TriangleBVH`, then
launches `kernels/direct.cl` over batches of points (batch bounds are launch arguments, so
nothing recompiles), checking `cancel()` between batches. Each batch's points go up, and its
results come back, through buffers sized from the device (`Runtime.batch_items`), so any number
of points fits; the BVH stays whole on the device and is refused up front if it cannot fit.
Each point gets, in RGB, E / pi: the radiance a white Lambertian surface reflects under the
lamps and the world (docs/design.md section 0). The kernel's header comment gives the per-light
method: exact unshadowed irradiance times a visible fraction from stratified shadow rays, with
a per-point hash rotation of the sample set, so results are deterministic and do not depend on
batching.

`direct_reference.py` holds the slow numpy twins (`direct_light_reference`,
`back_face_fraction_reference`): the same samples, every ray tested against every triangle,
float64 after the (float32) sample generation. Tests compare the two.

Conventions (Cycles, measured; see tests/core/test_direct_vs_cycles.py):
- point/spot of P watts: intensity P / (4 pi) W/sr, so E / pi = P cos / (4 pi^2 d^2). With a
  `radius`: Blender's "Soft Falloff" (default) makes it a disk facing the point, E / pi =
  P cos / (4 pi^2 (d^2 + r^2)); without it a sphere, which gives the hard light's value from
  outside. Spot cone: Cycles' smoothstep blend on the cosine (kernel/light/spot.h).
- sun of strength S: E / pi = S cos / pi.
- area light of P watts and area A: radiance P / (pi A) towards `direction` only.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .bvh import TriangleBVH
from .cl_runtime import cl
from .errors import PbgiError, raise_if_cancelled
from .records import BVH_ERROR_STACK, LIGHT_FLAG_SPHERE, LIGHT_FLAG_TWO_SIDED, LIGHT_RECORD_DTYPE
from .scene import (
    LIGHT_AREA_DISK,
    LIGHT_AREA_RECT,
    LIGHT_POINT,
    LIGHT_SPOT,
    LIGHT_SUN,
    LIGHT_TRIANGLE,
    Lights,
    SceneArrays,
    robust_size,
)
from .settings import BakeSettings

BVH_STACK_SIZE = 64
BVH_HIT_TIE = 1e-5
"""Closest hits within this relative distance of each other tie, and a back wins (bvh.h):
coincident faces that face each other (a box's bottom on the floor, a small box's bottom on a
bigger box's top) are met from inside the object whose back the ray meets. Without it a ray
from inside the lower of two stacked boxes met the floor as often as the box's bottom, and its
point counted as open (the clutter room's stacked boxes: 0.81 of the rays on backs, under
ENCLOSED_FROM)."""
AREA_NGON = 32          # polygon standing in for an ellipse in the closed-form irradiance
SPOT_RINGS = 16         # polar grid (rings x sectors) integrating a soft spot's cone, no rays
SPOT_SECTORS = 16
AREA_SMALL = 0.01       # lights smaller than this fraction of their distance: point form
RAY_FAR = 1e30
RAYS_PER_LAUNCH = 1 << 20  # batch size target: short launches keep cancel responsive
RAYS_PER_LAUNCH_GPU = 1 << 26
"""On GPUs: a launch of 1M rays (10k points at 97 rays each) keeps a fraction of an H100
busy; 64M rays are still well under a second there (bench_bake.py: the 4096^2 torus image
took 1322 direct-light launches and 9.7 s)."""


def rays_per_launch(rt) -> int:
    """Rays one launch of the point kernels should trace on `rt`'s device."""
    return RAYS_PER_LAUNCH_GPU if rt.info.is_gpu else RAYS_PER_LAUNCH
BVH_TOO_BIG_FIX = ("Bake fewer or simpler objects (Selected Only, a Decimate modifier) or use a "
                   "device with more memory.")



def soft_falloff_of(lights: Lights, soft_falloff=None) -> np.ndarray:
    """bool (L,): which point/spot lights use Blender's "Soft Falloff" (a disk of `radius`
    facing the point; Blender's default) rather than a sphere.

    Taken from `soft_falloff` if given, else from a `Lights.soft_falloff` field if the table has
    one, else True for all (the default of Blender 4.2+ lights).
    """
    if soft_falloff is None:
        soft_falloff = getattr(lights, "soft_falloff", None)
    if soft_falloff is None:
        return np.ones(lights.count, bool)
    arr = np.asarray(soft_falloff, bool).reshape(-1)
    if arr.shape[0] != lights.count:
        raise ValueError(f"soft_falloff: expected {lights.count} values, got {arr.shape[0]}")
    return arr


def light_records(lights: Lights, soft_falloff=None) -> np.ndarray:
    """`lights` as LIGHT_RECORD_DTYPE (L,) rows, in table order."""
    rec = np.zeros(lights.count, LIGHT_RECORD_DTYPE)
    for key in LIGHT_RECORD_DTYPE.names:
        if key != "flags":
            rec[key] = getattr(lights, key)
    rec["flags"] = np.where(soft_falloff_of(lights, soft_falloff), 0, LIGHT_FLAG_SPHERE)
    rec["flags"] |= np.where(lights.kind == LIGHT_TRIANGLE, LIGHT_FLAG_TWO_SIDED, 0)
    return rec


def kernel_defines() -> dict[str, object]:
    """The -D options of direct.cl (light type ids come from scene.py, the one source)."""
    return {
        "PBGI_LIGHT_POINT": LIGHT_POINT,
        "PBGI_LIGHT_SPOT": LIGHT_SPOT,
        "PBGI_LIGHT_SUN": LIGHT_SUN,
        "PBGI_LIGHT_AREA_RECT": LIGHT_AREA_RECT,
        "PBGI_LIGHT_AREA_DISK": LIGHT_AREA_DISK,
        "PBGI_LIGHT_TRIANGLE": LIGHT_TRIANGLE,
        "BVH_STACK_SIZE": BVH_STACK_SIZE,
        "BVH_HIT_TIE": f"{BVH_HIT_TIE!r}f",
        "AREA_NGON": AREA_NGON,
        "SPOT_RINGS": SPOT_RINGS,
        "SPOT_SECTORS": SPOT_SECTORS,
        "AREA_SMALL": f"{AREA_SMALL!r}f",
        "EMITTER_RAY_SHORT": f"{EMITTER_RAY_SHORT!r}f",
        "PBGI_RAY_FAR": f"{RAY_FAR!r}f",
        "PBGI_ULP_EPS": f"{ULP_EPS!r}f",
    }


EMITTER_RAY_SHORT = 1e-4
"""Shadow rays toward a point on an emissive triangle (LIGHT_TRIANGLE) stop this fraction of
their length short of it: the triangle is in the BVH, and its own hit must not shadow it."""

ULP_EPS = 8.0 * 2.0**-23
"""Per point, shadow-ray origins also move this many times its largest coordinate (a few float32
ulps): the kernels add it to `shadow_epsilon` (`ray_origins` is the twin)."""


def ray_origins(p: np.ndarray, n: np.ndarray, eps: float) -> np.ndarray:
    """Shadow-ray origins p + n (eps + ULP_EPS max|p|), per point (the twin of ray_origin)."""
    p = np.asarray(p, np.float64)
    return p + n * (eps + ULP_EPS * np.abs(p).max(axis=1, keepdims=True))


def shadow_epsilon(scene: SceneArrays, position: np.ndarray) -> float:
    """Offset of shadow-ray origins along the normal: 1e-4 of the scene's size
    (`robust_size`: a stray object far away must not make the offset as large as the objects,
    whose shadows would vanish). Each point adds a few float32 ulps of its own coordinates
    (`ray_origins`), so one object far from the origin does not move every ray."""
    points = np.asarray(position, np.float32).reshape(-1, 3)
    # The points' bounding box is all robust_size reads of them (14M texels: no float64 copy).
    corners = [np.stack([points.min(axis=0), points.max(axis=0)]).astype(np.float64)
               if points.shape[0] else np.zeros((0, 3))]
    if scene.triangle_count:
        corners.append(np.array(scene.bounds(), np.float64))
    pts = np.concatenate(corners)
    if pts.shape[0] == 0:
        return 1e-7
    area = float(scene.triangle_area().sum()) if scene.triangle_count else 0.0
    return max(1e-4 * robust_size(pts, area), 1e-7)


def check_points(position, normal) -> tuple[np.ndarray, np.ndarray]:
    """float32 contiguous copies of `position`, `normal` (N, 3), checked: finite, non-zero
    normals (ValueError naming what is wrong)."""
    p = np.ascontiguousarray(position, np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"position: expected shape (N, 3), got {p.shape}")
    n = np.ascontiguousarray(normal, np.float32)
    if n.shape != p.shape:
        raise ValueError(f"normal: expected shape {p.shape} like position, got {n.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
        raise ValueError("position, normal: contain NaN or infinite values")
    if p.shape[0] and np.min(np.linalg.norm(n, axis=1)) <= 0.0:
        raise ValueError("normal: contains zero-length normals")
    return p, n


def rays_per_point(scene: SceneArrays, settings: BakeSettings) -> int:
    """Shadow rays one point casts: 1 per hard lamp, `light_samples` per lamp with an extent,
    `world_samples` when the world is not black."""
    lt = scene.lights
    soft = ((lt.kind == LIGHT_AREA_RECT) | (lt.kind == LIGHT_AREA_DISK)
            | (lt.kind == LIGHT_TRIANGLE) | ((lt.kind == LIGHT_SUN) & (lt.sun_half_angle > 0))
            | (((lt.kind == LIGHT_POINT) | (lt.kind == LIGHT_SPOT)) & (lt.radius > 0)))
    rays = int(np.sum(np.where(soft, settings.light_samples, 1)))
    if np.any(scene.world_color > 0):
        rays += settings.world_samples
    return rays


def _upload_bvh(rt, bvh: TriangleBVH, extra: dict[str, np.ndarray], per_point: list[int]):
    """The BVH's nodes and triangles, then the `extra` arrays, on the device; refused with a
    clear DeviceError before anything is allocated when they do not fit next to one batch of
    64 points of `per_point` bytes per buffer."""
    arrays = {"nodes": bvh.nodes, "triangles": bvh.triangles, **extra}
    rt.check_fits(f"The shadow-ray BVH ({bvh.triangles.shape[0]:,} triangles)",
                  {k: v.nbytes for k, v in arrays.items()}, BVH_TOO_BIG_FIX,
                  headroom=64 * sum(per_point))
    return [rt.to_device(v) for v in arrays.values()]


def _point_batches(rt, count: int, batch: int, per_point: list[int], local: int):
    """Points per batch (at most `batch`, at least one work-group where memory allows) and a
    device buffer per entry of `per_point` (bytes per point) holding that many."""
    want = min(max(int(batch), 1), count)
    size = min(want, rt.batch_items(per_point, cap=max(want, local),
                                    multiple=min(local, want)))
    return size, [rt.empty(size * b) for b in per_point]


def _run_point_kernel(rt, name: str, scene: SceneArrays, p: np.ndarray, n: np.ndarray,
                      bvh: TriangleBVH | None, extra: dict[str, np.ndarray], out_floats: int,
                      batch: int, middle: Callable[[list, np.float32], tuple],
                      cancel: Callable[[], bool] | None, cancelled: str) -> np.ndarray:
    """The host side both per-point ray kernels of direct.cl share: kernel `name` runs over
    the points (float32 (N, 3) `p`, `n`) in device-sized batches against the scene's BVH (built
    if None) and the `extra` arrays (uploaded once), with arguments (begin, end, position,
    normal, nodes, node count, triangles, *middle(extra buffers, ray epsilon), out, error).
    Returns float32 (N, out_floats); `cancel()` before each batch raises BakeCancelled."""
    count = p.shape[0]
    bvh = TriangleBVH.build(scene) if bvh is None else bvh
    if bvh.depth > BVH_STACK_SIZE:
        raise PbgiError(f"The shadow-ray BVH is {bvh.depth} levels deep, more than the "
                        f"traversal stack of {BVH_STACK_SIZE}; split the scene.")
    kernel = rt.kernel("direct.cl", name, kernel_defines())
    per_point = [12, 12, 4 * out_floats]  # position, normal, result
    d_nodes, d_tris, *d_extra = _upload_bvh(rt, bvh, extra, per_point)
    d_err = rt.empty(4)
    rt.write(d_err, np.zeros(1, np.int32))
    # 64 work-items a group: a multiple of a GPU warp, and measured faster on PoCL than letting
    # the runtime choose; less where the device cannot run that many of this kernel.
    local = min(64, int(kernel.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE,
                                                   rt.device)))
    batch, (d_pos, d_nrm, d_out) = _point_batches(rt, count, batch, per_point, local)
    args = middle(d_extra, np.float32(shadow_epsilon(scene, p)))
    out = np.empty((count, out_floats), np.float32)
    for begin in range(0, count, batch):
        raise_if_cancelled(cancel, cancelled)
        end = min(begin + batch, count)
        size = -(-(end - begin) // local) * local
        rt.write(d_pos, p[begin:end])
        rt.write(d_nrm, n[begin:end])
        rt.launch(kernel, (size,), (local,), np.int32(0), np.int32(end - begin), d_pos,
                  d_nrm, d_nodes, np.int32(bvh.node_count), d_tris, *args, d_out, d_err)
        rt.read_into(out[begin:end], d_out)  # blocking: the batch is done
    err = rt.read(d_err, np.int32, (1,))[0]
    if err & BVH_ERROR_STACK:
        raise PbgiError("Shadow-ray BVH traversal overflowed its stack (BVH_STACK_SIZE "
                        f"{BVH_STACK_SIZE}); this is a bug, please report it.")
    return out


def direct_light(rt, scene: SceneArrays, position, normal, settings: BakeSettings, *,
                 bvh: TriangleBVH | None = None,
                 cancel: Callable[[], bool] | None = None,
                 soft_falloff=None, batch_points: int | None = None) -> np.ndarray:
    """E / pi from every lamp and the world at each point, with shadows. float32 (N, 3), RGB.

    `position`, `normal`: float (N, 3), world space, unit normals (normalized again on the
    device). `bvh` may be passed to reuse one built for `scene`. `cancel()` is called before
    each batch; True raises `BakeCancelled`. `soft_falloff`: bool (L,), see `soft_falloff_of`.
    `batch_points` overrides the batch size (tests).
    """
    p, n = check_points(position, normal)
    if p.shape[0] == 0:
        return np.zeros((0, 3), np.float32)
    lights = light_records(scene.lights, soft_falloff)
    world = scene.world_color
    if batch_points is None:
        batch_points = max(256, rays_per_launch(rt) // max(rays_per_point(scene, settings), 1))

    def middle(extra, eps):
        return (extra[0], np.int32(lights.shape[0]), np.float32(world[0]),
                np.float32(world[1]), np.float32(world[2]), eps,
                np.int32(settings.light_samples), np.int32(settings.world_samples))

    return _run_point_kernel(rt, "direct_light", scene, p, n, bvh, {"lights": lights}, 3,
                             batch_points, middle, cancel, "Direct lighting was cancelled.")


BACK_FACE_SAMPLES = 32


def back_face_fraction(rt, scene: SceneArrays, position, normal, *,
                       bvh: TriangleBVH | None = None, samples: int = BACK_FACE_SAMPLES,
                       max_open: int | None = None, emitters_two_sided: bool = True,
                       near: float = 0.0, far: float = RAY_FAR,
                       cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """Fraction of `samples` cosine-distributed rays from each point whose first hit is the
    back of a surface (kernel `back_face_fraction`). float32 (N,): 1 for a point enclosed by
    a closed object, 0 in the open. Same sample set as the world's occlusion rays.
    `max_open`: once that many rays met no back face the point stops and gets 0 (it is open:
    only fractions above 1 - max_open / samples matter to the caller); None = all rays.
    `emitters_two_sided`: the back of an emissive triangle counts as a front (it shines: a
    point behind a light panel is lit, not enclosed); False counts it as a back (for the light
    leaving a point: the panel hides the wall behind it). `near` > 0: a ray meeting any
    surface (either side) closer than `near` counts as a back-face ray too; back faces count
    only closer than `far` (contact.py)."""
    p, n = check_points(position, normal)
    if p.shape[0] == 0:
        return np.zeros(0, np.float32)

    def middle(_extra, eps):
        return (eps, np.int32(samples), np.int32(samples + 1 if max_open is None else max_open),
                np.int32(emitters_two_sided), np.float32(near), np.float32(far))

    out = _run_point_kernel(rt, "back_face_fraction", scene, p, n, bvh, {}, 1,
                            max(256, rays_per_launch(rt) // max(samples, 1)), middle, cancel,
                            "The bake was cancelled.")
    return out[:, 0]


def touching_triangle(rt, scene: SceneArrays, position, normal, *, samples: int, reach: float,
                      bvh: TriangleBVH | None = None,
                      cancel: Callable[[], bool] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The nearest triangle met on its front by `samples` cosine-distributed rays from each
    point within `reach` (kernel `touching_triangle`): (scene triangle index int64 (N,), -1 for
    none; its distance float32 (N,), `reach` for none)."""
    p, n = check_points(position, normal)
    if p.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.float32)
    bvh = TriangleBVH.build(scene) if bvh is None else bvh

    def middle(_extra, eps):
        return eps, np.int32(samples), np.float32(reach)

    out = _run_point_kernel(rt, "touching_triangle", scene, p, n, bvh, {}, 2,
                            max(256, rays_per_launch(rt) // max(samples, 1)), middle, cancel,
                            "The bake was cancelled.")
    tree_index = np.ascontiguousarray(out[:, 0]).view(np.int32).astype(np.int64)
    index = np.where(tree_index >= 0, bvh.triangle_order[np.maximum(tree_index, 0)], -1)
    return index, out[:, 1].copy()


def segment_blocked(rt, scene: SceneArrays, start, end, *, bvh: TriangleBVH | None = None,
                    cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """bool (N,): some triangle of the scene (either side) lies on the segment from `start`
    to `end` (float32 (N, 3) each; kernel `segment_blocked`)."""
    p = np.ascontiguousarray(start, np.float32).reshape(-1, 3)
    e = np.ascontiguousarray(end, np.float32).reshape(p.shape)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(e))):
        raise ValueError("start, end: contain NaN or infinite values")
    if p.shape[0] == 0:
        return np.zeros(0, bool)

    def middle(_extra, eps):
        return (eps,)

    out = _run_point_kernel(rt, "segment_blocked", scene, p, e, bvh, {}, 1,
                            rays_per_launch(rt), middle, cancel, "The bake was cancelled.")
    return out[:, 0] > 0.5
