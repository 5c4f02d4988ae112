"""The whole bake: scene arrays and receivers in, one RGB value per receiver out.

Pipeline (docs/design.md sections 1-7), every quantity expressed as E / pi, the radiance a white
Lambertian surface would reflect (Cycles' Diffuse bake convention):

1. surfels cover the scene (emissive ones twice, once facing backward: Cycles' emission shines
   from both sides of a face); the cluster tree is built over them once the surfels closed
   at every point are known (step 5) and left out (its fit on the device checked first, from
   the surfel count), and its nodes that an occluder separates are flagged.
2. direct light D at every surfel: lamps and world with shadow rays, plus emission seen directly:
   emissive triangles as lamps too (emitters.py) where there are few, else a gather of the
   emitted radiance, once per flat leaf of the tree as the bounces below.
3. bounces: B_1 = albedo * D, B_{k+1} = albedo * gather(B_k) at the surfels (one gather per flat
   leaf, shared by its surfels: bounced light is smooth; from B_3 on, per flat node of up to
   SMOOTH_GROUP surfels; once negligible, the rest as a geometric tail: bounces.py).
4. one final gather at the receivers of the summed radiance (emission if the direct pass is on,
   plus B_1 + ... + B_n if the indirect pass is on: the gather is linear in radiance), plus the
   lamps and world at the receivers for the direct pass; the COLOR pass multiplies by albedo.
5. closed shells (enclosure.py): surfels inside one (the floor under a box, the inside of a
   box with a lamp in it) emit nothing out of it, and receivers inside one see no light (a
   receiver whose inset lies inside another object but whose vertex does not gathers at the
   vertex); the raster cube would let the outside leak in (and out) through small coverage
   gaps.
   Surfels straddling a shell's boundary show their open part; surfels closed at every point
   (buried in another object) are left out of the tree.
6. contact (vertex receivers, `corners`): receivers whose corners lie partly in contact are
   split (contact.py); a receiver whose vertex stands on another surface (a box's bottom edge
   on the floor) drops the raster pixels below that surface's plane and adds the surface's
   light at its foot, traced there (contact_light.py).

The AO bake (`bake_type` "ao", `_bake_ao_on`) is one gather: every surfel within `ao_distance`
is an opaque occluder, and the result is the cosine-weighted fraction of the hemisphere (above
the face's own plane) that none covers, Cycles' AO bake (docs/design.md section 10); a
receiver touching a surface that faces against it sees nothing (contact).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .bounces import later_bounces
from .bvh import TriangleBVH
from .cl_runtime import Runtime, get_runtime, list_devices
from .cluster_tree import bounce_points, build_cluster_tree
from .contact import split_at_contact
from .contact_light import Feet, find_feet, foot_light
from .direct import direct_light
from .emitters import emitter_lights, emitter_samples, emitters_only, traced_at_receivers
from .enclosure import BURIED_BELOW, StraddlingSurfels, open_receivers, open_scale
from .errors import DeviceError, PbgiError
from .gather import Gatherer, check_tree_fits
from .occluded_clusters import occluder_flags
from .receivers import (
    DIRECT_INSET_RADII,
    INSET_RADII,
    ReceiverCorners,
    direct_light_points,
    inset_receivers,
    mean_direct_light,
    smooth_edges,
)
from .scene import Receivers, SceneArrays
from .settings import BakeSettings
from .stages import CancelFn, ProgressFn, Stages
from .surfels import Surfels, make_surfels, target_surfel_radius, with_back_emission
from .texel_lattice import TexelLattice, bake_lattice, gather_texels


@dataclass(frozen=True)
class BakeResult:
    """Bake output.

    - `rgb`: float32 (R, 3), one row per receiver in the receivers' order.
    - `corner_rgb`: float32 (C, 3) when the bake was given `corners`: the value of each mesh
      corner, where receivers split at contact (contact.py) differ from `rgb[corner_receiver]`.
    - `stats`: 'surfels', 'receivers', 'nodes', 'device', 'seconds' (stage -> seconds) and,
      for light bakes, 'gather_seconds': of the gathers' time, what sorting the receivers
      ('receiver order') and the batches of uploads, kernels and reads ('gather batches') took.
    """

    rgb: np.ndarray
    stats: dict = field(default_factory=dict)
    corner_rgb: np.ndarray | None = None


SMOOTH_SOLID_ANGLE = 5.0
"""The gathers of the third and later bounces accept clusters of up to this many times
`max_solid_angle`: measured on the accuracy suite at 8 bounces, the same error (interior 16.1%
-> 15.9%, closed room 4.2% -> 3.7%) in about 60% of the time."""

SMOOTH_GROUP = 16
"""The gathers of the third and later bounces run once per flat node of up to this many surfels
(`bounce_points`), the second bounce's once per flat leaf (8): measured on the accuracy suite
at 8 bounces (2026-12-23), enclosed_indirect_b8 3.02% -> 2.49%, interior_indirect_b8 9.25% ->
9.30%, interior_combined_b8 4.39% -> 4.42%, hard_combined_b8 3.82% -> 3.86%, the furnace the
same, in 0.7-0.85x of the bake's time (interior b8 31 -> 26 s on 2 cores). At 32 surfels the
hard-surface room loses (4.70%); the second bounce's gather at 16 too: 5.05% (both measured
with PLANE_JOINS on: docs/design.md section 4)."""

def bake(scene: SceneArrays, receivers: Receivers, settings: BakeSettings | None = None, *,
         device: str | None = None, runtime: Runtime | None = None,
         progress: ProgressFn | None = None, cancel: CancelFn | None = None,
         corners: ReceiverCorners | None = None,
         lattice: TexelLattice | None = None) -> BakeResult:
    """Bake the passes `settings` asks for at `receivers` (see the module docstring).

    `corners`: the mesh corners of vertex receivers; receivers whose corners are partly in
    contact with another object are then split (contact.py) and `corner_rgb` holds the value
    of every corner.

    `lattice`: where each receiver of an image bake sits in its image; with
    `settings.adaptive_texels` the gather then runs on a coarse lattice of texels and is
    interpolated where smooth (texel_lattice.py). Not with `corners`.

    `runtime` or `device` (an id or name part from `list_devices`) picks the device; `None` or
    "AUTO" tries every device, best first, until one succeeds (`stats["failed_devices"]` lists
    the ones that failed and why).
    """
    if settings is None:
        settings = BakeSettings()
    for name, value, kind in (("scene", scene, SceneArrays), ("receivers", receivers, Receivers),
                              ("settings", settings, BakeSettings)):
        if not isinstance(value, kind):
            raise ValueError(f"{name}: expected {kind.__name__}, got {type(value).__name__}")
    lattice = bake_lattice(lattice, receivers.count, corners is not None,
                           settings.adaptive_texels)
    light_passes = settings.use_direct or settings.use_indirect
    if receivers.count == 0:
        return BakeResult(np.zeros((0, 3), np.float32), {"receivers": 0, "surfels": 0},
                          None if corners is None else np.zeros((corners.count, 3), np.float32))
    bounce_gathers = settings.bounces - 1 if settings.use_indirect else 0
    if settings.bake_type == "ao":
        run = _bake_ao_on
        weights = {"surfels": 1, "tree": 1, "occlusion": 8}
    elif not light_passes:  # COLOR alone is the albedo
        return BakeResult(receivers.albedo.copy(), {"receivers": receivers.count, "surfels": 0},
                          None if corners is None else receivers.albedo[corners.corner_receiver])
    else:
        run = _bake_on
        weights = {"surfels": 1, "tree": 1,
                   "direct at surfels": 3 if settings.use_indirect else 0,
                   "emission at surfels": 2, "bounces": 4 * bounce_gathers,
                   "gather at receivers": 4, "enclosure": 1, "enclosed surfels": 1,
                   "direct at receivers": 2 if settings.use_direct else 0}
    weights["contact"] = 0 if corners is None else 1
    if runtime is not None or device not in (None, "", "AUTO"):
        rt = runtime or get_runtime(device)
        return _split_and_run(run, rt, scene, receivers, corners, settings,
                              Stages(progress, cancel, weights), progress, cancel,
                              bounce_gathers, lattice)
    # AUTO: the best device first (GPUs, then CPUs: PoCL last); if it fails (build error, out
    # of resources, gone), the next one, and the result says so.
    failures: list[str] = []
    for info in list_devices():
        try:
            rt = get_runtime(info.id)
            result = _split_and_run(run, rt, scene, receivers, corners, settings,
                                    Stages(progress, cancel, weights), progress, cancel,
                                    bounce_gathers, lattice)
        except DeviceError as exc:
            failures.append(f"{info.label}: {exc}")
            continue
        result.stats["failed_devices"] = failures
        return result
    if not failures:
        get_runtime(None)  # raises the clear "no OpenCL device" error
    raise DeviceError("Every OpenCL device failed; tried:\n" + "\n".join(failures))


CONTACT_STEP_RADII = 0.05
"""A corner's contact test point lies this many surfel radii from its vertex toward its face's
center (at most INSET_FRACTION of the way): Cycles evaluates a corner at its vertex, so only an
object whose boundary passes through the vertex itself (a table leg with its corner on a floor
vertex) gives the corners around it different values; one a little beside the vertex covers
all of them or none (contact.py)."""
CONTACT_REACH_STEPS = 2.0
"""A test ray meeting any surface within this many test steps counts as blocked."""


def _split_and_run(run, rt: Runtime, scene: SceneArrays, receivers: Receivers,
                   corners: ReceiverCorners | None, settings: BakeSettings, stages: Stages,
                   progress: ProgressFn | None, cancel: CancelFn | None,
                   bounce_gathers: int, lattice: TexelLattice | None = None) -> BakeResult:
    """`run` (the light or the AO bake) on `rt`, at the receivers split at contact first when
    `corners` are given (contact.py); the result's `rgb` keeps the given receivers' rows."""
    if corners is None:
        return run(rt, scene, receivers, settings, stages, progress, cancel, bounce_gathers,
                   lattice=lattice)
    stages.start("contact")
    radius0 = target_surfel_radius(scene, settings)
    bvh = TriangleBVH.build(scene)
    step = CONTACT_STEP_RADII * radius0
    split = split_at_contact(rt, scene, receivers, corners, max_step=step,
                             reach=CONTACT_REACH_STEPS * step, bvh=bvh, cancel=cancel)
    feet = None
    if settings.use_indirect and settings.bake_type != "ao":
        feet = find_feet(rt, scene, split.receivers,
                         replace(corners, corner_receiver=split.corner_receiver), step=step,
                         radius=radius0, res=settings.raster_resolution, bvh=bvh,
                         cancel=cancel)
    stages.finish()
    result = run(rt, scene, split.receivers, settings, stages, progress, cancel,
                 bounce_gathers, bvh=bvh, feet=feet)
    if feet is not None:
        result.stats["contact_feet"] = feet.count
    result.stats["contact_splits"] = int(split.split.size)
    result.stats["receivers"] = receivers.count
    return BakeResult(result.rgb[:receivers.count], result.stats,
                      result.rgb[split.corner_receiver])


def _surfels(scene: SceneArrays, settings: BakeSettings, stages: Stages, *,
             occlusion: bool) -> tuple[Surfels, float]:
    """The surfels (stage "surfels") and the target surfel radius. Light bakes give emitters
    their backward twins; the AO bake (`occlusion`) does not: both sides occlude anyway."""
    stages.start("surfels")
    surfels = make_surfels(scene, settings)
    if not occlusion:
        surfels = with_back_emission(surfels)
    stages.finish()
    if surfels.count == 0:
        raise PbgiError("Nothing to bake: the scene has no faces with area. Add mesh objects "
                        "with faces (objects hidden from render do not count).")
    return surfels, target_surfel_radius(scene, settings)


def _surfels_and_gatherer(rt: Runtime, scene: SceneArrays, settings: BakeSettings,
                          stages: Stages, *, occlusion: bool):
    """The surfels, the cluster tree over them and its Gatherer (stages "surfels" and "tree"),
    and the target surfel radius (`_surfels`)."""
    surfels, radius0 = _surfels(scene, settings, stages, occlusion=occlusion)
    tree, gatherer = _tree_and_gatherer(rt, surfels, settings, stages, radius0, occlusion)
    return surfels, tree, gatherer, radius0


def _tree_and_gatherer(rt: Runtime, surfels, settings: BakeSettings, stages: Stages,
                       radius0: float, occlusion: bool):
    """The cluster tree over `surfels` and its Gatherer (stage "tree")."""
    stages.start("tree")
    tree = build_cluster_tree(surfels)
    gatherer = _gatherer(rt, tree, settings, radius0, occlusion)
    stages.finish()
    return tree, gatherer


def _gatherer(rt: Runtime, tree, settings: BakeSettings, radius0: float,
              occlusion: bool) -> Gatherer:
    """The Gatherer of `tree` at the bake's settings (its nodes go to the device now)."""
    return Gatherer(rt, tree, res=settings.raster_resolution,
                    max_solid_angle=settings.max_solid_angle, offset=0.01 * radius0,
                    traversal=settings.traversal, reorder=settings.reorder,
                    occlusion=occlusion)


def direct_at_points(rt: Runtime, scene: SceneArrays, settings: BakeSettings,
                     bvh: TriangleBVH, cancel: CancelFn | None = None,
                     lit_by_emitters: SceneArrays | None = None
                     ) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The direct light a surface sends on at points (float32 (N, 3) positions, normals):
    lamps and world, and the lamps of `lit_by_emitters` (`emitters_only`: emissive triangles
    as lamps) at `emitter_samples` rays each."""

    def at(p: np.ndarray, n: np.ndarray) -> np.ndarray:
        light = direct_light(rt, scene, p, n, settings, bvh=bvh, cancel=cancel)
        if lit_by_emitters is not None:
            samples = emitter_samples(lit_by_emitters.lights)
            light = light + direct_light(rt, lit_by_emitters, p, n,
                                         replace(settings, light_samples=samples), bvh=bvh,
                                         cancel=cancel)
        return light

    return at


def direct_at_surfels(rt: Runtime, scene: SceneArrays, surfels: Surfels,
                      straddling: StraddlingSurfels,
                      settings: BakeSettings, bvh: TriangleBVH,
                      cancel: CancelFn | None = None,
                      lit_by_emitters: SceneArrays | None = None) -> np.ndarray:
    """`direct_at_points` at every surfel, float32 (S, 3): at its center, a straddling surfel
    at its open points (step 2 of the module docstring)."""
    at = direct_at_points(rt, scene, settings, bvh, cancel, lit_by_emitters)
    return straddling.direct(at(surfels.position, surfels.normal), at, surfels.normal)


def _bake_on(rt: Runtime, scene: SceneArrays, receivers: Receivers, settings: BakeSettings,
             stages: Stages, progress: ProgressFn | None, cancel: CancelFn | None,
             bounce_gathers: int, bvh: TriangleBVH | None = None,
             feet: Feet | None = None, lattice: TexelLattice | None = None) -> BakeResult:
    """The bake on one device (see the module docstring); `bvh`: the scene's, if built;
    `feet`: the receivers that stand on another surface (contact_light.py); `lattice`: the
    receivers' texels, to gather on a lattice of them (texel_lattice.py)."""
    # A tree too big for the device is refused before any buffer is made (from the surfel
    # count: the tree itself is built once, below, without the buried surfels).
    surfels, radius0 = _surfels(scene, settings, stages, occlusion=False)
    check_tree_fits(rt, surfels.count, settings.raster_resolution)
    if bvh is None and (settings.use_indirect or settings.use_direct):
        bvh = TriangleBVH.build(scene)
    # Surfels inside closed shells (the floor under a box, the inside of a box with a lamp in
    # it) send no light out of them: their radiance is scaled like that of enclosed receivers,
    # so a cluster that mixes them with the outside does not leak their light.
    # A surfel straddling a shell's boundary shows its open part (enclosure.py).
    stages.start("enclosed surfels")
    straddling = StraddlingSurfels.find(rt, scene, surfels, bvh, cancel)
    stages.finish()
    # Surfels closed at every point are left out: silenced, they still covered, and at a
    # concave junction of overlapping objects they darkened the front layer (enclosure.py).
    buried = straddling.buried
    if buried.any() and not buried.all():  # (all of them: nothing is open to see anyway)
        surfels, straddling = surfels.subset(~buried), straddling.subset(~buried)
    stages.start("tree")
    tree = build_cluster_tree(surfels)
    stages.finish()
    # Clusters whose parts an occluder separates (a ceiling's along the top of a wall between
    # a lit and a dim room) are opened, never splatted whole; those with objects standing on
    # them (boxes on a floor) are splatted only when smaller (occluded_clusters.py).
    stages.start("separated clusters")
    tree.nodes["flags"] |= occluder_flags(rt, scene, tree, radius0, bvh, cancel)
    stages.finish()
    gatherer = _gatherer(rt, tree, settings, radius0, occlusion=False)
    surfel_open = straddling.open[:, None]

    gather_seconds = {"receiver order": 0.0, "gather batches": 0.0}

    def run_gather(pos, nrm, radiance, geo=None, accept=None, report=stages.report
                   ) -> np.ndarray:
        out = gatherer.gather(pos, nrm, radiance * surfel_open, geometric_normal=geo,
                              max_solid_angle=accept, cancel=cancel, progress=report)
        gather_seconds["receiver order"] += gatherer.last_order_seconds
        gather_seconds["gather batches"] += gatherer.last_kernel_seconds
        return out

    emission = surfels.emission.astype(np.float32)
    has_emission = bool(np.any(emission > 0))
    radiance_sum, first_bounce = np.zeros_like(emission), np.zeros_like(emission)
    bounces_gathered = 0
    emission_seen = np.zeros_like(emission)  # at the surfels, where emission is gathered
    # Few emissive triangles: lamps for the surfels and, in smaller bakes, the receivers, ray
    # traced (emitters.py).
    emitters = emitter_lights(scene) if has_emission else None
    lit_by_emitters = None if emitters is None else emitters_only(scene, emitters)
    gather_emission = has_emission and emitters is None
    trace_emitters_at_receivers = traced_at_receivers(receivers.count, emitters)
    if settings.use_indirect:
        stages.start("direct at surfels")
        direct_s = direct_at_surfels(rt, scene, surfels, straddling, settings, bvh, cancel,
                                     lit_by_emitters)
        stages.finish()
        if gather_emission or bounce_gathers:
            # Light that bounces is smooth: gather once per flat leaf, not at every surfel,
            # except in leaves that straddle a shell's boundary (the wall behind a light
            # panel and beside it), where it is not.
            point_pos, point_nrm, surfel_point = bounce_points(tree, straddling.open)
        if gather_emission:
            stages.start("emission at surfels")
            # A straddling surfel takes the emission seen at its open part, as it takes the
            # lamps' light there (the wall piece half behind a panel is lit by its front):
            # gathered at the centroid of its open points, in the same launch.
            rows, centroid = straddling.open_centroids()
            at = run_gather(np.concatenate([point_pos, centroid]),
                            np.concatenate([point_nrm, surfels.normal[rows]]), emission)
            emission_seen = at[:point_pos.shape[0]][surfel_point]
            emission_seen[rows] = at[point_pos.shape[0]:]
            direct_s = direct_s + emission_seen
            stages.finish()
        bounce = surfels.albedo * direct_s
        radiance_sum += bounce
        first_bounce = bounce
        # Light bounced twice or more is smooth: coarser clusters (SMOOTH_SOLID_ANGLE times
        # the setting) after the first bounce gather, and the later bounce gathers run once
        # per flat node of up to SMOOTH_GROUP surfels instead of once per leaf.
        smooth = min(1.0, SMOOTH_SOLID_ANGLE * settings.max_solid_angle)
        if bounce_gathers > 1:
            smooth_pos, smooth_nrm, smooth_point = bounce_points(tree, straddling.open,
                                                                 SMOOTH_GROUP)

        def gather_bounce(k: int, light: np.ndarray) -> np.ndarray:
            stages.start("bounces")
            pos, nrm, point_of = ((smooth_pos, smooth_nrm, smooth_point) if k
                                  else (point_pos, point_nrm, surfel_point))
            at_points = run_gather(pos, nrm, light, accept=smooth if k else None)[point_of]
            stages.finish()
            return at_points

        # Once negligible, the bounces not yet gathered as a geometric tail (bounces.py).
        later, bounces_gathered = later_bounces(gather_bounce, bounce, surfels.albedo,
                                                surfels.area, bounce_gathers, radiance_sum)
        radiance_sum += later

    final_radiance = radiance_sum if settings.use_indirect else np.zeros_like(emission)
    if settings.use_direct and not trace_emitters_at_receivers:
        final_radiance = final_radiance + emission
    position = inset_receivers(receivers, INSET_RADII * radius0)
    value = np.zeros((receivers.count, 3), np.float32)
    if feet is None or not settings.use_indirect:
        feet = Feet.none()
    receiver_open = None
    lattice_stats = {}
    if np.any(final_radiance > 0):
        stages.start("enclosure")
        # An inset inside another object moves back to its vertex where that is open.
        position, receiver_open = open_receivers(rt, scene, receivers, position,
                                                 DIRECT_INSET_RADII * radius0, bvh, cancel)
        stages.finish()
        stages.start("gather at receivers")
        # A receiver standing on a surface drops the pixels below that surface's plane: what
        # it sees there is the surface at its foot (contact_light.py).
        mask_normal = receivers.geometric_normal.copy()
        mask_normal[feet.receiver] = feet.plane_normal
        if lattice is None:
            gathered = run_gather(position, receivers.normal, final_radiance, mask_normal)
        else:  # texels: on a lattice of them, those not wholly open each (texel_lattice.py)
            on_lattice = gather_texels(
                lattice, receivers.position, receivers.normal, lambda rows: run_gather(
                    position[rows], receivers.normal[rows], final_radiance,
                    mask_normal[rows], report=None),
                radius0, receiver_open < 1.0, stages.report)
            gathered, lattice_stats = on_lattice.value, on_lattice.stats()
        if feet.count:
            gathered[feet.receiver] += foot_light(
                feet, surfels, direct_at_points(rt, scene, settings, bvh, cancel,
                                                lit_by_emitters),
                radiance_sum - first_bounce, straddling.center_open(), emission_seen)
        value += gathered * receiver_open[:, None]
        stages.finish()
    if settings.use_direct:
        stages.start("direct at receivers")
        # At a smooth-shaded edge the direct light is the mean of the vertex's and the
        # gather's inset's, unless that lies inside another object (receivers.py).
        if receiver_open is None:  # no gather ran: only the smooth edges' insets matter
            smooth = np.flatnonzero(smooth_edges(receivers))
            receiver_open = np.ones(receivers.count, np.float32)
            receiver_open[smooth] = open_scale(rt, scene, position[smooth],
                                               receivers.geometric_normal[smooth], bvh, cancel)
        at, edge = direct_light_points(receivers, position, radius0,
                                       receiver_open < BURIED_BELOW)
        normal = np.concatenate([receivers.normal, receivers.normal[edge]])
        traced = direct_light(rt, scene, at, normal, settings, bvh=bvh, cancel=cancel)
        if trace_emitters_at_receivers:
            traced += direct_light(rt, lit_by_emitters, at, normal, settings, bvh=bvh,
                                   cancel=cancel)
        value += mean_direct_light(traced, edge)
        stages.finish()
    if settings.use_color:
        value = value * receivers.albedo
    else:
        # Cycles' Diffuse bake divides the diffuse light by the diffuse albedo, and a surface
        # (or a channel) without a diffuse component bakes 0: an emission-only emitter too.
        value = np.where(receivers.albedo > 0, value, 0.0)
    stats = {"surfels": surfels.count, "receivers": receivers.count, "nodes": tree.node_count,
             "device": rt.info.label, "seconds": dict(stages.seconds),
             "gather_seconds": gather_seconds, "bounce_gathers": bounces_gathered,
             **lattice_stats}
    if progress is not None:
        progress("done", 1.0)
    return BakeResult(np.maximum(value, 0).astype(np.float32), stats)


def _bake_ao_on(rt: Runtime, scene: SceneArrays, receivers: Receivers, settings: BakeSettings,
                stages: Stages, progress: ProgressFn | None, cancel: CancelFn | None,
                _bounce_gathers: int = 0, bvh: TriangleBVH | None = None,
                feet: Feet | None = None, lattice: TexelLattice | None = None) -> BakeResult:
    """The AO bake on one device (see the module docstring): grey, 1 where nothing is within
    `ao_distance`. Emission, lamps and albedo play no part; back faces occlude too. It traces
    no rays: `bvh` is not needed. `lattice`: as `_bake_on`'s."""
    del bvh, feet
    surfels, tree, gatherer, radius0 = _surfels_and_gatherer(rt, scene, settings, stages,
                                                             occlusion=True)
    stages.start("occlusion")
    position = inset_receivers(receivers, INSET_RADII * radius0)
    black = np.zeros((surfels.count, 3), np.float32)

    def gather_rows(rows: np.ndarray, report=stages.report) -> np.ndarray:
        return gatherer.gather(position[rows], receivers.normal[rows], black,
                               geometric_normal=receivers.geometric_normal[rows],
                               max_distance=settings.ao_distance, cancel=cancel,
                               progress=report)

    lattice_stats = {}
    if lattice is None:
        unoccluded = gather_rows(np.arange(receivers.count))
    else:
        on_lattice = gather_texels(lattice, receivers.position, receivers.normal,
                                   lambda rows: gather_rows(rows, None), radius0,
                                   progress=stages.report)
        unoccluded, lattice_stats = on_lattice.value, on_lattice.stats()
    stages.finish()
    # No enclosure scale here (section 7's): at the footprint of a box without a bottom face
    # it zeroed floor points that Cycles sees partly open (cornell_ao 3.64% -> 2.70% without
    # it); contact (the kernel's) covers the closed cases.
    stats = {"surfels": surfels.count, "receivers": receivers.count, "nodes": tree.node_count,
             "device": rt.info.label, "seconds": dict(stages.seconds), **lattice_stats}
    if progress is not None:
        progress("done", 1.0)
    # Coverage is additive (overlaps make up for gaps), so the sum can leave 0..1 slightly.
    return BakeResult(np.clip(unoccluded, 0.0, 1.0).astype(np.float32), stats)
