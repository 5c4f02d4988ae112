"""The glue between Blender and the engine: extract -> receivers -> bake -> write back.

Three steps, so a later modal operator can run the middle one in a worker thread:

- `prepare_bake()` (main thread, reads bpy only): settings snapshot, pre-flight checks, scene
  extraction, each target's UV map (made for it with Create Lightmap UVs), the memory checks.
- `run_bake()` (any thread, no bpy): `build_receivers()`, the receivers of every target mesh
  (one per vertex and corner normal for color attributes, one per covered texel for images:
  UV rasterization, seconds for big images, so it runs here, cancellable), concatenated;
  then `addon.core.bake.bake` on those arrays.
- `finish_bake()` (main thread): split the result per object and write the color attributes,
  or fill each object's image, extend its margin and save (or pack) it.

Nothing in the scene changes before `finish_bake()`, and that first checks every target again,
so a failed or cancelled bake leaves the scene as it was. `bake_scene()` runs all three.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.errors import DeviceError, PbgiError, raise_if_cancelled
from ..core.receivers import ReceiverCorners, vertex_receivers
from ..core.scene import Receivers
from ..core.settings import BakeSettings, OutputSettings
from ..core.stages import CancelFn, ProgressFn
from ..core.surfels import target_surfel_radius
from ..core.texel_lattice import TexelLattice
from ..core.texels import (
    EDGE_CLEARANCE_RADII,
    TexelCoverage,
    UVTooLarge,
    available_host_memory,
    image_bake_bytes,
)
from ..core.texels_device import (
    extend_margin_on,
    rasterize_uv_on,
    texel_receivers_on,
    texel_runtime,
)
from . import devices, preferences, preflight, properties, writeback
from .extract import BakeTarget, Extraction, extract_scene


@dataclass
class BakeReport:
    """What a finished bake did.

    - `baked`: names of the objects whose mesh got the attribute (or whose image was made).
    - `images`: names of the images written (image target).
    - `messages`: warnings and notes for the user (skipped objects, fallbacks), in order.
    - `stats`: the engine's stats ('surfels', 'receivers', 'nodes', 'device', 'seconds').
    - `seconds`: wall time of the whole bake, extraction and write-back included.
    """

    baked: list[str] = field(default_factory=list)
    images: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    seconds: float = 0.0

    def summary(self) -> str:
        """One line for the status bar and the CLI."""
        device = self.stats.get("device", "?")
        return (f"pbgi: baked {len(self.baked)} object(s) in {self.seconds:.2f} s on {device} "
                f"({self.stats.get('surfels', 0)} surfels, "
                f"{self.stats.get('receivers', 0)} receivers)")


@dataclass
class _TargetSlice:
    target: BakeTarget
    start: int                  # first receiver of this target in the concatenated receivers
    stop: int
    corner_receiver: np.ndarray | None  # int32 (C,), receiver (from start) of each corner
    coverage: TexelCoverage | None = None  # image target: the texel of each receiver
    new_uv: np.ndarray | None = None  # float32 (C, 2): lightmap UVs to add as a new UV map


@dataclass
class _PendingImage:
    """A target of the image target whose texels are still to be found (`build_receivers`)."""

    target: BakeTarget
    uv: np.ndarray               # float32 (T, 3, 2), the baked triangles' UVs
    uv_name: str                 # the UV map they come from (for messages)
    new_uv: np.ndarray | None    # float32 (C, 2): lightmap UVs pbgi made for it, if any


@dataclass
class BakeJob:
    """Everything one bake needs between its steps (see the module docstring).
    `receivers` and `slices` are filled by `build_receivers()` from `pending` (the targets of
    a vertex bake, or `_PendingImage`s)."""

    output: OutputSettings
    settings: BakeSettings
    device: str | None
    extraction: Extraction
    messages: list[str]
    started: float
    pending: list = field(default_factory=list)
    receivers: Receivers | None = None
    corners: ReceiverCorners | None = None  # vertex targets: every slice's corners, in order
    slices: list[_TargetSlice] = field(default_factory=list)
    result: Any = None  # addon.core.bake.BakeResult once run_bake() is done
    image_folder: str | None = None  # image target: save here instead of //pbgi/<blend>/


def _shared_mesh_filter(targets: list[BakeTarget], messages: list[str]) -> list[BakeTarget]:
    """One target per mesh datablock: a mesh shared by several objects holds one result."""
    by_mesh: dict[int, list[BakeTarget]] = {}
    for target in sorted(targets, key=lambda t: t.object_name):
        by_mesh.setdefault(target.mesh.as_pointer(), []).append(target)
    kept = []
    for group in by_mesh.values():
        kept.append(group[0])
        if len(group) > 1:
            others = ", ".join(f"'{t.object_name}'" for t in group[1:])
            messages.append(f"Mesh '{group[0].mesh_name}' is shared by objects "
                            f"'{group[0].object_name}', {others}; it holds one result, baked "
                            f"where '{group[0].object_name}' is (make the mesh single-user to "
                            f"bake each)")
    return sorted(kept, key=lambda t: t.object_name)


def prepare_bake(scene, depsgraph, settings_override: dict[str, Any] | None = None, *,
                 image_folder: str | None = None) -> BakeJob:
    """Check settings and scene, extract it and build the receivers; changes nothing.
    `image_folder`: where the image target saves its .exr files (default
    `//pbgi/<blend name>/`)."""
    started = time.perf_counter()
    values = properties.snapshot(scene.pbgi, settings_override)
    settings = properties.to_bake_settings(values)
    output = properties.to_output_settings(values)
    if settings.bake_type == "ao":
        distance = properties.world_ao_distance(scene)
        if not (math.isfinite(distance) and distance > 0):
            raise PbgiError(f"The world's AO distance is {distance}; set World > Light "
                            f"Settings > Distance to a positive distance")
        settings = dataclasses.replace(settings, ao_distance=distance)
    images = output.target == "IMAGE_TEXTURES"
    if images:
        # A folder we cannot write is an error before any work (nothing is created yet).
        writeback.image_folder(image_folder, create=False)
    problem = devices.opencl_problem()
    if problem:
        raise DeviceError(problem)
    name = output.attribute_name
    want = None
    if output.selected_only:
        view_layer = depsgraph.view_layer

        def want(obj) -> bool:
            return obj.select_get(view_layer=view_layer)

    extraction = extract_scene(scene, depsgraph, want_target=want,
                               needs_light=settings.bake_type == "diffuse" and (
                                   settings.use_direct or settings.use_indirect),
                               uv_maps=images)
    messages = list(extraction.messages)
    targets = []
    # Objects sharing a mesh hold one color attribute, but each gets its own image.
    candidates = (sorted(extraction.targets, key=lambda t: t.object_name) if images
                  else _shared_mesh_filter(extraction.targets, messages))
    for target in candidates:
        linked = writeback.linked_from(target.mesh)
        if linked and (not images or target.triangle_uv(output.uv_layer) is None):
            # Its mesh cannot take an attribute (or a lightmap UV map); it still takes part
            # in the light of the others.
            messages.append(f"Object '{target.object_name}': its mesh '{target.mesh_name}' is "
                            f"linked from {linked} and cannot be changed; it is not baked (it "
                            f"still casts and bounces light; Object > Relations > Make Local "
                            f"to bake it)")
        elif np.all(np.isfinite(target.position[target.corner_point])):
            targets.append(target)
        else:
            messages.append(f"Object '{target.object_name}' has NaN or infinite vertex "
                            f"coordinates; it is not baked (fix or delete those vertices)")
    if not targets:
        # The objects that were there but left out say why (a zero scale, no faces with
        # area, NaN coordinates), which the general advice would hide.
        why = [m for m in messages if m.startswith("Object ") and ("skipped" in m
                                                                   or "not baked" in m)]
        raise PbgiError(preflight.nothing_to_bake(output.selected_only, why))
    editing = [t.object_name for t in targets
               if getattr(scene.objects.get(t.object_name), "mode", "") == "EDIT"]
    if editing:
        raise PbgiError(preflight.edit_mode(editing))
    for target in targets:
        if images:
            writeback.check_image_writable(writeback.image_name(target.object_name, name),
                                           overwrite=output.overwrite,
                                           object_name=target.object_name)
            continue
        writeback.check_writable(target.mesh, name, overwrite=output.overwrite,
                                 object_name=target.object_name)
        others = _other_scenes_using(target.mesh, scene)
        if others:
            messages.append(f"Mesh '{target.mesh_name}' (object '{target.object_name}') is "
                            f"also in scene {', '.join(repr(s) for s in others)}: its "
                            f"'{name}' attribute there now holds this scene's bake (make the "
                            f"mesh single-user, or bake each scene into its own Attribute "
                            f"name)")
        if target.projected:
            messages.append(f"Object '{target.object_name}': its modifiers change the topology; "
                            f"the original mesh's corners are baked at their nearest points on "
                            f"the modified surface")

    pending = _image_plan(targets, output, messages) if images else targets
    return BakeJob(output=output, settings=settings,
                   device=preferences.device_argument(output.device),
                   extraction=extraction, messages=messages, started=started, pending=pending,
                   image_folder=image_folder)


def build_receivers(job: BakeJob, progress: ProgressFn | None = None,
                    cancel: CancelFn | None = None) -> None:
    """Fill `job.receivers` and `job.slices` from `job.pending` (no bpy: runs on the bake
    thread). Vertex targets: `vertex_receivers` per mesh; images: `_texel_slices`. `cancel()`
    is checked between objects and inside UV rasterization (BakeCancelled)."""
    if job.receivers is not None:
        return
    if job.output.target == "IMAGE_TEXTURES":
        job.slices, parts = _texel_slices(job, progress, cancel)
        job.receivers = Receivers.concatenate(parts)
        return
    slices, parts, corner_parts, start = [], [], [], 0
    for target in job.pending:
        raise_if_cancelled(cancel)
        if progress is not None:
            progress("receivers", 0.0)
        # Receivers sit a little inside their faces (see `vertex_receivers`).
        vr = vertex_receivers(target.position.astype(np.float32), target.corner_point,
                              target.corner_normal, target.corner_albedo,
                              corner_face_center=target.corner_face_center,
                              corner_face_normal=target.corner_face_normal)
        count = vr.receivers.count
        slices.append(_TargetSlice(target, start, start + count, vr.corner_receiver))
        parts.append(vr.receivers)
        corner_parts.append(vr.corners)
        start += count
    job.slices, job.receivers = slices, Receivers.concatenate(parts)
    # Corners for the split at contact (core/contact.py); a mesh without corners has none.
    if all(c is not None or p.count == 0 for c, p in zip(corner_parts, parts)):
        kept = [(c, p.count) for c, p in zip(corner_parts, parts) if c is not None]
        job.corners = ReceiverCorners.concatenate([c for c, _ in kept], [n for _, n in kept])


def _other_scenes_using(mesh, scene) -> list[str]:
    """Names of the other scenes with an object whose mesh is `mesh`."""
    import bpy

    if mesh.users <= 1:
        return []
    return sorted(s.name for s in bpy.data.scenes if s != scene
                  and any(o.data == mesh for o in s.objects if o.type == "MESH"))


def _image_plan(targets: list[BakeTarget], output: OutputSettings, messages: list[str]
                ) -> list[_PendingImage]:
    """Each target's UV map for the image target (main thread: lightmap UVs read the mesh),
    and the memory check; targets without one are left out with a message."""
    size = output.image_size
    uv_name = output.uv_layer
    with_uv = []
    for target in targets:
        found = target.triangle_uv(uv_name)
        new_uv = None
        if found is None and output.create_lightmap_uvs:
            new_uv = _lightmap_uvs(target, size, output.margin, messages)
            if new_uv is not None:
                found = (new_uv[target.triangle_corners], writeback.LIGHTMAP_UV)
        if found is None:
            what = f"UV map named '{uv_name}'" if uv_name else "UV map"
            messages.append(f"Object '{target.object_name}' has no {what}, which baking into "
                            f"an image needs; it is not baked (add one: UV Editing > Unwrap"
                            + (", or clear UV Map in pbgi's Output settings" if uv_name else "")
                            + ")")
            continue
        with_uv.append(_PendingImage(target, found[0], found[1], new_uv))
    if not with_uv:
        names = ", ".join(f"'{t.object_name}'" for t in targets)
        raise PbgiError(f"Nothing to bake into images: no object has a UV map ({names}); add "
                        f"UV maps (UV Editing > Unwrap) or set Target to Color Attribute")
    need = image_bake_bytes(size, len(with_uv))
    have = available_host_memory()
    if have is not None and need > have:
        raise PbgiError(f"Image Size {size} for {len(with_uv)} object(s) needs about "
                        f"{need / 2**30:.1f} GiB of memory and {have / 2**30:.1f} GiB are "
                        f"available; lower Image Size (Output) or bake fewer objects at once "
                        f"(Selected Only)")
    return with_uv


def _texel_slices(job: BakeJob, progress: ProgressFn | None, cancel: CancelFn | None
                  ) -> tuple[list[_TargetSlice], list[Receivers]]:
    """One receiver per covered texel of each pending target's image (no bpy): on the bake's
    OpenCL device, or in numpy where it has none or it fails."""
    size = job.output.image_size
    rt = texel_runtime(job.device)
    messages = job.messages
    scene = job.extraction.scene
    # Texels keep half a surfel radius from their triangle's edges (texel_receivers).
    clearance = EDGE_CLEARANCE_RADII * target_surfel_radius(scene, job.settings)
    slices, parts, start = [], [], 0
    for item in job.pending:
        raise_if_cancelled(cancel)
        if progress is not None:
            progress("texels", 0.0)
        target, uv = item.target, item.uv
        who = f"Object '{target.object_name}' (UV map '{item.uv_name}')"
        if not np.all(np.isfinite(uv)):
            messages.append(f"{who} has NaN or infinite UV coordinates; it is not baked "
                            f"(fix the UV map, e.g. UV > Unwrap)")
            continue
        try:
            coverage = rasterize_uv_on(rt, uv, size, cancel=cancel)
        except UVTooLarge as exc:
            messages.append(f"{who}: {exc}; it is not baked")
            continue
        if coverage.overlap_texels:
            messages.append(f"{who}: UV islands overlap on {coverage.overlap_texels} texels; "
                            f"those texels hold one of the overlapping faces (unwrap without "
                            f"overlaps, e.g. UV > Pack Islands)")
        if coverage.wrapped_triangles:
            messages.append(f"{who}: {coverage.wrapped_triangles} triangles have UVs outside "
                            f"0..1; they are wrapped into the image")
        if coverage.degenerate_triangles:
            messages.append(f"{who}: {coverage.degenerate_triangles} triangles have zero area "
                            f"in UV space and get no texels")
        if coverage.count == 0:
            messages.append(f"{who} covers no texel of a {size} x {size} image; it is not "
                            f"baked")
            continue
        rows = target.triangle_start + coverage.triangle
        receivers = texel_receivers_on(
            rt, coverage, scene.triangle_vertices[target.triangle_start:target.triangle_stop],
            scene.triangle_normals[target.triangle_start:target.triangle_stop],
            albedo=scene.albedo_at(rows, coverage.bary), min_edge_distance=clearance,
            cancel=cancel)
        slices.append(_TargetSlice(target, start, start + receivers.count, None, coverage,
                                   item.new_uv))
        parts.append(receivers)
        start += receivers.count
    if not slices:
        raise PbgiError(f"Nothing to bake into images: no object's UV map covers a texel of a "
                        f"{size} x {size} image; check the UV maps or raise Image Size")
    return slices, parts


def run_bake(job: BakeJob, progress: ProgressFn | None = None,
             cancel: CancelFn | None = None) -> None:
    """The receivers, then the engine's bake of `job` (numpy and OpenCL only: safe off the
    main thread)."""
    from ..core import bake as core_bake  # the engine; imported late so the UI loads fast

    build_receivers(job, progress, cancel)
    # Image targets: each object's texels, so the gather can run on a lattice of them (one
    # lattice image per object, even where objects share an image: their texels never mix).
    images = [(sl.coverage.texel, sl.coverage.size) for sl in job.slices
              if sl.coverage is not None]
    lattice = TexelLattice.of_images(images) if images else None
    result = core_bake.bake(job.extraction.scene, job.receivers, job.settings,
                            device=job.device, progress=progress, cancel=cancel,
                            corners=job.corners, lattice=lattice)
    rgb = np.asarray(result.rgb)
    if rgb.shape != (job.receivers.count, 3):
        raise PbgiError(f"The engine returned {rgb.shape} values for {job.receivers.count} "
                        f"receivers")
    job.result = result


def finish_bake(job: BakeJob) -> BakeReport:
    """Write the result of `run_bake()` into every target mesh; returns the report."""
    if job.result is None:
        raise PbgiError("finish_bake() called before run_bake() finished")
    name = job.output.attribute_name
    if job.output.target == "IMAGE_TEXTURES":
        return _finish_images(job, name)
    domain = job.output.attribute_domain
    for sl in job.slices:  # again: the scene may have changed while a modal bake ran
        writeback.check_writable(sl.target.mesh, name, overwrite=job.output.overwrite,
                                 object_name=sl.target.object_name)
        if len(sl.target.mesh.loops) != sl.corner_receiver.shape[0]:
            raise PbgiError(f"Object '{sl.target.object_name}' changed during the bake; "
                            f"bake again")
    rgb = np.asarray(job.result.rgb, np.float32)
    corner_values = getattr(job.result, "corner_rgb", None)
    baked = []
    corner_start = 0
    for sl in job.slices:
        corners = sl.corner_receiver.shape[0]
        if corner_values is not None:
            # Values per corner (the bake had job.corners): receivers split at contact differ
            # within a vertex.
            corner_rgb = np.asarray(corner_values[corner_start:corner_start + corners],
                                    np.float32)
        else:
            corner_rgb = rgb[sl.start:sl.stop][sl.corner_receiver]
        corner_start += corners
        writeback.write_color_attribute(sl.target.mesh, name, domain, corner_rgb,
                                        sl.target.corner_vertex)
        baked.append(sl.target.object_name)
    return _report(job, baked, [], [])


def _report(job: BakeJob, baked: list[str], images: list[str], notes: list[str]) -> BakeReport:
    stats = dict(getattr(job.result, "stats", {}) or {})
    messages = list(job.messages) + notes
    for failure in stats.get("failed_devices", []):
        messages.append(f"OpenCL device failed, so the bake ran on {stats.get('device', '?')} "
                        f"instead: {failure.splitlines()[0]}")
    return BakeReport(baked=baked, images=images, messages=messages, stats=stats,
                      seconds=time.perf_counter() - job.started)


def _finish_images(job: BakeJob, name: str) -> BakeReport:
    """Fill each target's image with its texels' values, extend the margin, save or pack."""
    overwrite = job.output.overwrite
    margin = job.output.margin
    for sl in job.slices:  # again: the scene may have changed while a modal bake ran
        writeback.check_image_writable(writeback.image_name(sl.target.object_name, name),
                                       overwrite=overwrite, object_name=sl.target.object_name)
    folder = writeback.image_folder(job.image_folder)
    rgb = np.asarray(job.result.rgb, np.float32)
    rt = texel_runtime(job.device)
    images = []
    for sl in job.slices:
        cov = sl.coverage
        pixels = np.zeros((cov.size * cov.size, 3), np.float32)
        pixels[cov.texel] = rgb[sl.start:sl.stop]
        pixels = extend_margin_on(rt, pixels.reshape(cov.size, cov.size, 3), cov.mask(),
                                  margin)
        images.append((writeback.image_name(sl.target.object_name, name),
                       sl.target.object_name, pixels))
    notes = writeback.write_images(images, folder, half=job.output.image_depth == "16")
    for sl in job.slices:  # the images are saved: now the new lightmap UV maps
        if sl.new_uv is not None:
            writeback.write_lightmap_uv(sl.target.mesh, sl.new_uv)
            notes.append(f"Object '{sl.target.object_name}' had no UV map to bake into; pbgi "
                         f"made '{writeback.LIGHTMAP_UV}' (Clear removes it)")
    return _report(job, [sl.target.object_name for sl in job.slices],
                   [n for n, _, _ in images], notes)


def _lightmap_uvs(target: BakeTarget, size: int, margin: int, messages: list[str]
                  ) -> np.ndarray | None:
    """Lightmap UVs for a target without the UV map the image target needs (Create Lightmap
    UVs): one island per face, `LIGHTMAP_PAD` texels apart, or None (with a message) when its
    modifiers change the topology (the UV map is stored on the original mesh)."""
    from ..core.lightmap import lightmap_uvs

    if target.projected:
        messages.append(f"Object '{target.object_name}': its modifiers change the topology, so "
                        f"pbgi cannot make lightmap UVs for it; apply the modifiers or unwrap "
                        f"it (UV Editing > Unwrap)")
        return None
    mesh = target.mesh
    start = np.empty(len(mesh.polygons), np.int64)
    total = np.empty(len(mesh.polygons), np.int64)
    mesh.polygons.foreach_get("loop_start", start)
    mesh.polygons.foreach_get("loop_total", total)
    pad = max(2.0, min(float(margin), float(LIGHTMAP_PAD)))
    try:
        return lightmap_uvs(target.position[target.corner_point], start, total, size, pad)
    except ValueError as exc:
        messages.append(f"Object '{target.object_name}': {exc}; it is not baked")
        return None


LIGHTMAP_PAD = 4  # texels around each lightmap island (at most the margin, at least 2)


def bake_scene(scene, depsgraph, settings_override: dict[str, Any] | None = None, *,
               progress: ProgressFn | None = None, cancel: CancelFn | None = None,
               image_folder: str | None = None) -> BakeReport:
    """Bake `scene` (evaluated in `depsgraph`) with its `scene.pbgi` settings, `settings_override`
    (property name -> value) applied on top without changing the scene's settings.

    `image_folder`: where the image target saves (default `//pbgi/<blend name>/` beside the
    .blend).
    Raises `PbgiError` (nothing written) on failure; returns a `BakeReport`.
    """
    job = prepare_bake(scene, depsgraph, settings_override, image_folder=image_folder)
    run_bake(job, progress=progress, cancel=cancel)
    return finish_bake(job)
