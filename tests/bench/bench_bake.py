"""The whole core bake, stage by stage, on one OpenCL device: wall time per stage, device time
per kernel and per transfer kind (OpenCL profiling events), peak host and device memory.

    python tests/bench/bench_bake.py [--device NVIDIA] [--scenes cornell,interior,interior_ao,torus]
        [--image-size 4096] [--subdivide 2] [--repeat 2] [--cube-parts 1,6]
        [--resolutions 8,12] [--texels adaptive,every] [--json out/bench_bake.json]

No bpy: the scenes are arrays (`addon.core.bake.bake` is what the Blender edge calls after
extraction), so this runs on the GPU machine too.

- `cornell`: the sample Cornell box (`tests/bench/data/cornell_box.npz`, exported from
  `sample_blends/cornell_box.blend`), one receiver per distinct vertex and normal, default
  settings (direct + indirect + color, 1 bounce).
- `interior`: the accuracy suite's apartment interior (`tests/bench/data/interior.scene.npz`,
  exported by `export_suite.py`), every triangle split into 4^`--subdivide` (the mesh a user
  would have after subdividing, >= 100k vertex receivers at 2), 8 bounces.
- `interior_ao`: the same receivers, the AO bake (`bake_type` "ao") within 1 m, as the suite's
  `interior_ao` reference.
- `torus`: a 200k-triangle torus on a floor, lit by a sun and a point lamp, baked into a
  `--image-size`^2 image (texel receivers: `rasterize_uv`, `texel_receivers`, `extend_margin`
  on the bake's device as the add-on runs them, `addon.core.texels_device`'s `*_on`, are the
  "texels" stage), 1 bounce, the gather on the texel lattice (`texel_lattice.py`, as the
  add-on bakes images); `--texels adaptive,every` bakes it on the lattice and at every texel
  (`name/every`) in one run and prints how far the two images differ.

Each scene is baked `--repeat` times; the fastest is reported (the first also builds the
kernels). Host memory is the tracemalloc peak of one further bake (numpy reports its arrays to
tracemalloc), device memory the runtime's peak of live buffers. Prints a table per scene and
writes JSON (`--json`). `--cube-parts 1,6` bakes every scene once per value of the stack
gather's `cube_parts` (gather.py; default: what `auto_cube_parts` picks for the device), the
scenes' results then keyed `name/pN`; `--resolutions 8,12` likewise per raster resolution
(`name/rN`), so a change of the default is timed against the old one in one run.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(HERE))

import addon.core.gather as gather_module  # noqa: E402
from addon.core.bake import bake  # noqa: E402
from addon.core.cl_runtime import Runtime  # noqa: E402
from addon.core.receivers import vertex_receivers  # noqa: E402
from addon.core.scene import (  # noqa: E402
    LIGHT_POINT,
    LIGHT_SUN,
    Lights,
    Receivers,
    SceneArrays,
    make_light,
)
from addon.core.settings import BakeSettings  # noqa: E402
from addon.core.surfels import target_surfel_radius  # noqa: E402
from addon.core.texel_lattice import TexelLattice  # noqa: E402
from addon.core.texels import EDGE_CLEARANCE_RADII  # noqa: E402
from addon.core.texels_device import (  # noqa: E402
    extend_margin_on,
    rasterize_uv_on,
    texel_receivers_on,
)
from bench_texels import torus  # noqa: E402

DATA = HERE / "data"
MARGIN = 16


def subdivide(scene: SceneArrays, levels: int) -> SceneArrays:
    """Every triangle split into 4^levels (midpoint subdivision, normals interpolated), as a
    mesh subdivided without smoothing; materials and objects follow their triangles."""
    if levels <= 0:
        return scene
    if scene.albedo_maps is not None:
        raise SystemExit("subdivide: scenes with texture maps are not supported")
    v, n = scene.triangle_vertices, scene.triangle_normals
    mat, obj = scene.triangle_material, scene.triangle_object
    for _ in range(levels):
        m = [(v[:, a] + v[:, b]) * 0.5 for a, b in ((0, 1), (1, 2), (2, 0))]
        mn = [(n[:, a] + n[:, b]) for a, b in ((0, 1), (1, 2), (2, 0))]
        mn = [x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-30) for x in mn]
        v = np.concatenate([np.stack(t, 1) for t in (
            (v[:, 0], m[0], m[2]), (m[0], v[:, 1], m[1]), (m[2], m[1], v[:, 2]),
            (m[0], m[1], m[2]))])
        n = np.concatenate([np.stack(t, 1) for t in (
            (n[:, 0], mn[0], mn[2]), (mn[0], n[:, 1], mn[1]), (mn[2], mn[1], n[:, 2]),
            (mn[0], mn[1], mn[2]))])
        mat, obj = np.tile(mat, 4), np.tile(obj, 4)
    return replace(scene, triangle_vertices=v.astype(np.float32),
                   triangle_normals=n.astype(np.float32), triangle_material=mat,
                   triangle_object=obj)


def scene_vertex_receivers(scene: SceneArrays) -> Receivers:
    """One receiver per distinct (vertex, corner normal, albedo) of the scene's triangles, as
    the Blender edge's vertex target makes them (vertices welded by position)."""
    corners = scene.triangle_vertices.reshape(-1, 3)
    key = np.round(corners.astype(np.float64) * 1e5).astype(np.int64)
    _, corner_vertex, = np.unique(key, axis=0, return_inverse=True)[:2]
    corner_vertex = corner_vertex.reshape(-1)
    vertex_position = np.zeros((int(corner_vertex.max()) + 1, 3), np.float32)
    vertex_position[corner_vertex] = corners
    tv = scene.triangle_vertices
    face_normal = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    face_normal /= np.maximum(np.linalg.norm(face_normal, axis=1, keepdims=True), 1e-30)
    albedo = scene.material_albedo[scene.triangle_material]
    return vertex_receivers(
        vertex_position, corner_vertex, scene.triangle_normals.reshape(-1, 3),
        np.repeat(albedo, 3, axis=0), np.repeat(tv.mean(axis=1), 3, axis=0),
        np.repeat(face_normal, 3, axis=0)).receivers


def torus_scene(triangles: int) -> tuple[SceneArrays, np.ndarray, np.ndarray]:
    """The torus of `bench_texels.py` (lifted onto a 6 x 6 m floor) lit by a sun and a point
    lamp; also its UVs (T, 3, 2) and the number of its triangles (the first rows)."""
    position, normal, uv = torus(triangles)
    position = position + np.array([0.0, 0.0, 0.36], np.float32)
    floor = np.array([[[-3, -3, 0], [3, -3, 0], [3, 3, 0]], [[-3, -3, 0], [3, 3, 0], [-3, 3, 0]]],
                     np.float32)
    up = np.broadcast_to(np.array([0, 0, 1], np.float32), floor.shape)
    t = position.shape[0]
    lights = Lights.concatenate([
        make_light(LIGHT_SUN, direction=(0.4, 0.3, -1.0), power=(3.0, 2.8, 2.5),
                   sun_half_angle=0.01, name="Sun"),
        make_light(LIGHT_POINT, position=(0.0, 0.0, 2.0), power=(200.0, 200.0, 200.0),
                   radius=0.1, name="Lamp")])
    scene = SceneArrays(
        triangle_vertices=np.concatenate([position, floor]).astype(np.float32),
        triangle_normals=np.concatenate([normal, up]).astype(np.float32),
        triangle_material=np.concatenate([np.zeros(t, np.int32), np.ones(2, np.int32)]),
        material_albedo=np.array([[0.8, 0.3, 0.2], [0.7, 0.7, 0.7]], np.float32),
        material_emission=np.zeros((2, 3), np.float32), lights=lights,
        world_color=np.array([0.05, 0.06, 0.08], np.float32),
        triangle_object=np.concatenate([np.zeros(t, np.int32), np.ones(2, np.int32)]),
        object_names=("Torus", "Floor"), material_names=("Clay", "Floor"))
    return scene, uv, t


class Job:
    """One scene to bake: its arrays, receivers (or how to make them) and settings."""

    def __init__(self, name: str, scene: SceneArrays, settings: BakeSettings,
                 receivers: Receivers | None = None, texels=None):
        self.name, self.scene, self.settings = name, scene, settings
        self.receivers = receivers
        self.texels = texels  # (uv, triangle count, image size) for the image target

    def with_settings(self, settings: BakeSettings) -> Job:
        """The same scene and receivers baked with other settings."""
        return Job(self.name, self.scene, settings, self.receivers, self.texels)

    def make_receivers(self, rt: Runtime | None) -> tuple[Receivers, object]:
        """The receivers (texel receivers are made here, on `rt` as the add-on makes them:
        the "texels" stage)."""
        if self.texels is None:
            return self.receivers, None
        uv, t, size = self.texels
        coverage = rasterize_uv_on(rt, uv, size)
        radius0 = target_surfel_radius(self.scene, self.settings)
        rec = texel_receivers_on(rt, coverage, self.scene.triangle_vertices[:t],
                                 self.scene.triangle_normals[:t],
                                 albedo=np.broadcast_to(self.scene.material_albedo[0],
                                                        (coverage.count, 3)),
                                 min_edge_distance=EDGE_CLEARANCE_RADII * radius0)
        return rec, coverage


def jobs(names: list[str], args) -> list[Job]:
    out = []
    for name in names:
        if name == "cornell":
            scene = SceneArrays.load_npz(DATA / "cornell_box.npz")
            out.append(Job(name, scene, BakeSettings(), scene_vertex_receivers(scene)))
        elif name == "interior":
            scene = subdivide(SceneArrays.load_npz(DATA / "interior.scene.npz"), args.subdivide)
            out.append(Job(name, scene, BakeSettings(bounces=8), scene_vertex_receivers(scene)))
        elif name == "interior_ao":
            scene = subdivide(SceneArrays.load_npz(DATA / "interior.scene.npz"), args.subdivide)
            out.append(Job(name, scene, BakeSettings(bake_type="ao", ao_distance=1.0),
                           scene_vertex_receivers(scene)))
        elif name == "torus":
            scene, uv, t = torus_scene(args.triangles)
            out.append(Job(name, scene, BakeSettings(), texels=(uv, t, args.image_size)))
        else:
            raise SystemExit(f"unknown scene {name!r} (cornell, interior, interior_ao, torus)")
    return out


def run_once(job: Job, rt: Runtime) -> dict:
    """One bake of `job`: wall seconds per stage (texels included), device seconds per stage
    and per kernel / transfer, peak device bytes."""
    rt.profile_report()  # forget what ran before
    rt.reset_peak()
    device_by_stage: dict[str, float] = {}
    per_kernel: dict[str, dict] = {}
    current = ["texels" if job.texels else "receivers"]

    def collect(stage: str) -> None:
        report = rt.profile_report()
        device_by_stage[stage] = device_by_stage.get(stage, 0.0) + sum(
            r["seconds"] for r in report.values())
        for what, row in report.items():
            acc = per_kernel.setdefault(what, {"calls": 0, "seconds": 0.0, "bytes": 0})
            for k in acc:
                acc[k] += row[k]

    def progress(stage: str, _fraction: float) -> None:
        if stage != current[0]:
            collect(current[0])
            current[0] = stage

    start = time.perf_counter()
    receivers, coverage = job.make_receivers(rt)
    t_texels = time.perf_counter() - start
    result = bake(job.scene, receivers, job.settings, runtime=rt, progress=progress,
                  lattice=lattice_of(coverage))
    if coverage is not None:
        t0 = time.perf_counter()
        image = np.zeros((coverage.size * coverage.size, 3), np.float32)
        image[coverage.texel] = result.rgb
        filled = np.zeros(coverage.size * coverage.size, bool)
        filled[coverage.texel] = True
        extend_margin_on(rt, image.reshape(coverage.size, coverage.size, 3),
                         filled.reshape(coverage.size, coverage.size), MARGIN)
        t_texels += time.perf_counter() - t0
    total = time.perf_counter() - start
    collect(current[0])
    stages = {"texels": t_texels} if coverage is not None else {}
    stages.update(result.stats["seconds"])
    return {"total": total, "stages": stages, "device_by_stage": device_by_stage,
            "per_kernel": per_kernel, "gather_seconds": result.stats.get("gather_seconds", {}),
            "device_peak_bytes": rt.device_bytes_peak, "receivers": receivers.count,
            "surfels": result.stats["surfels"], "triangles": job.scene.triangle_count,
            "rgb": result.rgb, "where": None if coverage is None else (
                receivers.position, receivers.normal, coverage.texel, coverage.size),
            "lattice_step": result.stats.get("lattice_step"),
            "lattice_gathered": result.stats.get("lattice_gathered")}


def worst_texels(adaptive: np.ndarray, every: np.ndarray, position: np.ndarray,
                 normal: np.ndarray, texel: np.ndarray, size: int, count: int = 5) -> list[dict]:
    """Where the lattice's image differs most from the every-texel one: per receiver row, its
    texel (x, y), position, normal, both values, and the every-texel values of the texels
    beside it (a lone outlier or a feature the lattice smoothed over). `texel`: each row's
    flat texel index, ascending (`TexelCoverage.texel`)."""
    diff = np.abs(adaptive.astype(np.float64) - every).max(axis=1)
    out = []
    for k in np.argsort(-diff)[:count]:
        x, y = int(texel[k]) % size, int(texel[k]) // size
        beside = np.array([(y + dy) * size + x + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                           if dx or dy])
        rows = np.minimum(np.searchsorted(texel, beside), texel.size - 1)
        rows = rows[texel[rows] == beside]
        out.append({"row": int(k), "texel": [x, y],
                    "position": np.round(position[k].astype(np.float64), 4).tolist(),
                    "normal": np.round(normal[k].astype(np.float64), 3).tolist(),
                    "lattice": np.round(adaptive[k].astype(np.float64), 4).tolist(),
                    "every": np.round(every[k].astype(np.float64), 4).tolist(),
                    "neighbors_every": np.round(every[rows].mean(axis=1).astype(np.float64),
                                                4).tolist()})
    return out


def lattice_of(coverage) -> TexelLattice | None:
    """The image bake's texel lattice (texel_lattice.py), as the add-on passes it."""
    if coverage is None:
        return None
    return TexelLattice.of_images([(coverage.texel, coverage.size)])


def host_peak(job: Job, rt: Runtime) -> int:
    """Peak bytes of host allocations (tracemalloc) during one more bake."""
    tracemalloc.start()
    try:
        receivers, coverage = job.make_receivers(rt)
        bake(job.scene, receivers, job.settings, runtime=rt, lattice=lattice_of(coverage))
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def table(name: str, run: dict) -> str:
    total = run["total"]
    mib_device, mib_host = run["device_peak_bytes"] / 2**20, run["host_peak_bytes"] / 2**20
    lines = [f"{name}: {run['receivers']} receivers, {run['surfels']} surfels, "
             f"{run['triangles']} triangles; total {total:.3f} s; peak device "
             f"{mib_device:.1f} MiB, host {mib_host:.1f} MiB",
             f"  {'stage':24s} {'wall s':>8s} {'share':>6s} {'device s':>9s} {'host s':>8s}"]
    for stage, sec in run["stages"].items():
        dev = run["device_by_stage"].get(stage, 0.0)
        lines.append(f"  {stage:24s} {sec:8.3f} {sec / total:6.1%} {dev:9.3f} "
                     f"{max(sec - dev, 0.0):8.3f}")
    if run.get("lattice_step"):
        lines.append(f"  texel lattice: first step {run['lattice_step']}, gathered at "
                     f"{run['lattice_gathered']} of {run['receivers']} receivers "
                     f"({run['lattice_gathered'] / max(run['receivers'], 1):.1%})")
    for what, sec in run["gather_seconds"].items():
        lines.append(f"  {'  of gathers: ' + what:24s} {sec:8.3f} {sec / total:6.1%}")
    lines.append(f"  {'kernel / transfer':32s} {'calls':>6s} {'device s':>9s} {'MiB':>8s}")
    for what, row in sorted(run["per_kernel"].items(), key=lambda kv: -kv[1]["seconds"]):
        lines.append(f"  {what:32s} {row['calls']:6d} {row['seconds']:9.4f} "
                     f"{row['bytes'] / 2**20:8.1f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default=None, help="device id or name part (default best)")
    parser.add_argument("--scenes", default="cornell,interior,torus")
    parser.add_argument("--image-size", type=int, default=4096)
    parser.add_argument("--triangles", type=int, default=200_000)
    parser.add_argument("--subdivide", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--cube-parts", default="",
                        help="comma-separated gather cube_parts to compare (default: auto)")
    parser.add_argument("--resolutions", default="",
                        help="comma-separated raster resolutions to compare (default: the "
                             "settings' default)")
    parser.add_argument("--texels", default="adaptive",
                        help="comma-separated image-bake gathers to compare: adaptive (on a "
                             "texel lattice, the default) and every (at every texel); with "
                             "both, the table also gives their difference")
    parser.add_argument("--json", type=Path, default=REPO / "out" / "bench_bake.json")
    args = parser.parse_args(argv)
    rt = Runtime(args.device, profile=True)
    print(f"device: {rt.info.label}", flush=True)
    results = {}
    texts = []
    parts_list = [int(p) for p in args.cube_parts.split(",") if p] or [None]
    resolutions = [int(r) for r in args.resolutions.split(",") if r] or [None]
    auto_parts = gather_module.auto_cube_parts
    texel_modes = [m for m in args.texels.split(",") if m]
    if not texel_modes or set(texel_modes) - {"adaptive", "every"}:
        raise SystemExit("--texels: adaptive, every or both")
    for base_job in jobs([s for s in args.scenes.split(",") if s], args):
        modes = texel_modes if base_job.texels else ["adaptive"]
        variants = [(parts, resolution, mode) for resolution in resolutions
                    for parts in parts_list for mode in modes]
        images = {}
        for parts, resolution, mode in variants:
            job = base_job if resolution is None else base_job.with_settings(
                replace(base_job.settings, raster_resolution=resolution))
            if mode == "every":
                job = job.with_settings(replace(job.settings, adaptive_texels=False))
            # The bake builds its Gatherer with the automatic cube_parts: pin it per variant.
            gather_module.auto_cube_parts = (auto_parts if parts is None
                                             else lambda is_gpu, res, n, p=parts: p)
            try:
                runs = [run_once(job, rt) for _ in range(max(args.repeat, 1))]
                best = min(runs, key=lambda r: r["total"])
                best["host_peak_bytes"] = host_peak(job, rt)
            finally:
                gather_module.auto_cube_parts = auto_parts
            best["settings"] = {"bounces": job.settings.bounces, "cube_parts": parts,
                                "raster_resolution": job.settings.raster_resolution,
                                "image_size": job.texels[2] if job.texels else None}
            name = job.name + ("" if parts is None else f"/p{parts}") + (
                "" if resolution is None else f"/r{resolution}") + (
                "/every" if mode == "every" else "")
            images[(parts, resolution, mode)] = best.pop("rgb")
            where = best.pop("where")
            for run in runs:  # the others' arrays are not kept
                run.pop("rgb", None)
                run.pop("where", None)
            results[name] = best
            texts.append(table(name, best))
            every = images.get((parts, resolution, "every"))
            adaptive = images.get((parts, resolution, "adaptive"))
            if every is not None and adaptive is not None:
                diff = adaptive.astype(np.float64) - every
                best["adaptive_vs_every"] = {
                    "relative_rmse": float(np.sqrt(np.mean(diff ** 2) / np.mean(
                        every.astype(np.float64) ** 2))),
                    "max_abs": float(np.abs(diff).max()),
                    "p999_abs": float(np.quantile(np.abs(diff).max(axis=1), 0.999)),
                    "worst": worst_texels(adaptive, every, *where)}
                texts[-1] += (f"\n  adaptive vs every texel: relative RMSE "
                              f"{best['adaptive_vs_every']['relative_rmse']:.3%}, 99.9% of "
                              f"texels within {best['adaptive_vs_every']['p999_abs']:.4f}, max "
                              f"{best['adaptive_vs_every']['max_abs']:.4f}")
                for row in best["adaptive_vs_every"]["worst"][:3]:
                    texts[-1] += (f"\n    texel {row['texel']} at {row['position']}: "
                                  f"lattice {row['lattice']}, every {row['every']}; "
                                  f"neighbors (every) {row['neighbors_every']}")
            print(texts[-1], flush=True)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"device": rt.info.label, "machine": platform.node(),
                                     "python": platform.python_version(),
                                     "numpy": np.__version__, "scenes": results,
                                     "table": "\n\n".join(texts)}, indent=1))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
