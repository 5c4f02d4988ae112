"""Emissive triangles as lights: the light emitters send to the surfels, ray traced.

How it works
------------
Cycles samples emissive meshes as lights. pbgi gathered their light at the surfels from the
cluster tree instead, a whole gather at every bounce point (13 of the suite interior's 20 s on
two cores, for one light panel), whose raster cube resolves a panel poorly up close: the wall
1 cm behind it, the pieces beside its edges (docs/design.md section 7). Each emissive
triangle becomes a `LIGHT_TRIANGLE` lamp instead: Lambert's exact polygon irradiance times the
visible share of `light_samples` shadow rays, from both sides (Cycles' emission is
two-sided), the path area lamps take in `direct.cl`. A scene with more than
MAX_EMITTER_LIGHTS emissive triangles (an emissive mesh of thousands) keeps the gather: every
surfel would trace rays to every triangle (at least one each, `emitter_samples`). The
receivers' own view of emitters (the direct pass) is traced the same way while receivers x
triangles stays within RECEIVER_EMITTER_PAIRS, else it comes from the final gather.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .scene import LIGHT_TRIANGLE, Lights, SceneArrays

MAX_EMITTER_LIGHTS = 256
"""Most emissive triangles sent to the surfels as lights; more are gathered (see above)."""

RECEIVER_EMITTER_PAIRS = 2_000_000
"""The receivers' direct view of the emitters is traced too (`light_samples` rays per receiver
and triangle) while receivers x emissive triangles stays within this; a bigger bake (a 4096^2
image) takes it from the final gather, which costs nothing more there. Up close the gather
resolves a panel's back side poorly: 0.1 m above a panel facing away from it, the ceiling
read 2.24 where the panel gives 4.58 (tests/cl/test_emitters.py)."""

EMITTER_SAMPLES = 4
EMITTER_RAYS = 64
"""Shadow rays per surfel and emissive triangle: EMITTER_SAMPLES, fewer where there are more
than EMITTER_RAYS / EMITTER_SAMPLES triangles (at least one each; `emitter_samples`). The
lamps take `light_samples`, but the surfels' light only bounces, and the gathers that carry
it average each receiver over many surfels, whose samples are rotated apart (direct.cl);
each triangle's unshadowed share is exact whatever the count."""


def emitter_samples(lights: Lights) -> int:
    """Shadow rays per surfel for each of the emitter `lights` (see EMITTER_RAYS)."""
    return int(np.clip(EMITTER_RAYS // max(lights.count, 1), 1, EMITTER_SAMPLES))


def emitter_lights(scene: SceneArrays) -> Lights | None:
    """The scene's emissive triangles as two-sided LIGHT_TRIANGLE lamps (corner, edges, unit
    geometric normal, power = radiance * pi * area, so E / pi = radiance * form factor), or
    None when there are none or more than MAX_EMITTER_LIGHTS."""
    emission = scene.material_emission[scene.triangle_material].astype(np.float64)
    rows = np.flatnonzero(np.any(emission > 0, axis=1))
    if rows.size == 0 or rows.size > MAX_EMITTER_LIGHTS:
        return None
    corners = scene.triangle_vertices[rows].astype(np.float64)
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    cross = np.cross(e1, e2)
    length = np.linalg.norm(cross, axis=1)
    keep = length > 0  # degenerate triangles emit nothing
    if not np.any(keep):
        return None
    rows, corners, e1, e2 = rows[keep], corners[keep], e1[keep], e2[keep]
    cross, length = cross[keep], length[keep]
    count = rows.size
    zeros = np.zeros(count, np.float32)
    return Lights(
        kind=np.full(count, LIGHT_TRIANGLE, np.int32),
        position=corners[:, 0].astype(np.float32),
        direction=(cross / length[:, None]).astype(np.float32),
        axis_u=e1.astype(np.float32), axis_v=e2.astype(np.float32),
        power=(emission[rows] * (np.pi * 0.5 * length)[:, None]).astype(np.float32),
        radius=zeros, spot_cos_half=np.full(count, -1.0, np.float32), spot_smooth=zeros,
        sun_half_angle=zeros, name=tuple(f"emissive triangle {t}" for t in rows))


def traced_at_receivers(receiver_count: int, lights: Lights | None) -> bool:
    """Whether the receivers' direct view of the emitter `lights` is traced (see
    RECEIVER_EMITTER_PAIRS) rather than gathered."""
    return lights is not None and receiver_count * lights.count <= RECEIVER_EMITTER_PAIRS


def emitters_only(scene: SceneArrays, lights: Lights) -> SceneArrays:
    """The scene lit by the emitter `lights` alone (no lamps, black world), its geometry the
    same (so the same BVH serves it)."""
    return replace(scene, lights=lights, world_color=np.zeros(3, np.float32))
