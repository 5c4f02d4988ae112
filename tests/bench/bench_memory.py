"""Memory benchmark (issue 6, item 4): peak host and device memory of whole bakes of 1M and 5M
receivers (no bpy).

    python tests/bench/bench_memory.py [--sizes 1000000,5000000] [--surfel-budget 100000]
        [--bounces 1] [--max-solid-angle 0.1] [--raster-resolution 6] [--traversal auto]
        [--device NAME] [--json out/bench_memory.json]

The scene is a room (6 x 6 x 3, walls, floor and ceiling as subdivided quads) with two boxes on
the floor and a point light under the ceiling; the receivers are random points on its faces
(area-weighted, the faces' normals and albedos). Each size is one `bake()` (indirect pass,
`--bounces`; a coarser gather than the defaults, `--max-solid-angle 0.1` and
`--raster-resolution 6`, so that 5M receivers take minutes on two CPU cores) in a fresh
subprocess, so the peak resident set (`ru_maxrss`) is that size's alone. Per size it prints the
host memory before the bake (the scene and the receivers) and at its peak, the peak of device
memory held by the runtime's buffers (`Runtime.device_bytes_peak`, the tree whole plus one batch
of receivers), the time of the bake and receivers per second. The JSON (`--json`) holds every
row, the stage times, the settings, the device and the table.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from addon.core.bake import bake  # noqa: E402
from addon.core.cl_runtime import get_runtime  # noqa: E402
from addon.core.scene import LIGHT_POINT, Lights, Receivers, SceneArrays  # noqa: E402
from addon.core.settings import BakeSettings  # noqa: E402


def quad(center, half_u, half_v, n: int) -> np.ndarray:
    """float32 (2 n^2, 3, 3): an n x n grid of triangles over center +- half_u +- half_v,
    facing u x v."""
    c, u, v = (np.asarray(a, np.float64) for a in (center, half_u, half_v))
    s = np.linspace(-1.0, 1.0, n + 1)
    grid = c + s[:, None, None] * u + s[None, :, None] * v
    a, b = grid[:-1, :-1].reshape(-1, 3), grid[1:, :-1].reshape(-1, 3)
    d, e = grid[:-1, 1:].reshape(-1, 3), grid[1:, 1:].reshape(-1, 3)
    return np.concatenate([np.stack([a, b, e], 1), np.stack([a, e, d], 1)]).astype(np.float32)


def box(center, half, n: int, inward: bool) -> list[np.ndarray]:
    """The six faces of a box as quads, facing out (or in, for the room)."""
    c = np.asarray(center, np.float64)
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = np.zeros(3), np.zeros(3)
            u[(axis + 1) % 3], v[(axis + 2) % 3] = half[(axis + 1) % 3], half[(axis + 2) % 3]
            offset = np.zeros(3)
            offset[axis] = sign * half[axis]
            facing_out = sign > 0  # u x v points along +axis
            if facing_out == inward:
                u, v = v, u
            faces.append(quad(c + offset, u, v, n))
    return faces


def room_scene() -> SceneArrays:
    """The room, two boxes and a 300 W point light (see the module docstring)."""
    parts = [(box((0, 0, 1.5), (3, 3, 1.5), 24, inward=True), (0.7, 0.7, 0.7)),
             (box((-1.2, -0.8, 0.5), (0.5, 0.5, 0.5), 8, inward=False), (0.8, 0.2, 0.2)),
             (box((1.0, 1.0, 0.75), (0.6, 0.4, 0.75), 8, inward=False), (0.2, 0.7, 0.3))]
    tris, mats = [], []
    for k, (faces, _) in enumerate(parts):
        tv = np.concatenate(faces)
        tris.append(tv)
        mats.append(np.full(len(tv), k, np.int32))
    tv, mat = np.concatenate(tris), np.concatenate(mats)
    n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    z3 = np.zeros((1, 3), np.float32)
    lights = Lights(kind=np.array([LIGHT_POINT]), position=np.float32([[0, 0, 2.7]]),
                    direction=np.float32([[0, 0, -1]]), axis_u=z3, axis_v=z3,
                    power=np.float32([[300, 300, 300]]), radius=np.zeros(1),
                    spot_cos_half=np.zeros(1), spot_smooth=np.zeros(1),
                    sun_half_angle=np.zeros(1), name=("Light",))
    corner_normals = np.repeat(n[:, None], 3, axis=1).astype(np.float32)
    return SceneArrays(triangle_vertices=tv, triangle_normals=corner_normals,
                       triangle_material=mat, material_albedo=[p[1] for p in parts],
                       material_emission=[(0, 0, 0)] * len(parts), lights=lights,
                       world_color=(0, 0, 0), triangle_object=mat,
                       object_names=("room", "box_a", "box_b"))


def random_receivers(scene: SceneArrays, count: int, seed: int = 6) -> Receivers:
    """`count` points spread over the faces by area, with their face's normal and albedo."""
    rng = np.random.default_rng(seed)
    tv = scene.triangle_vertices.astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]), axis=1)
    tri = rng.choice(len(tv), size=count, p=area / area.sum())
    r1, r2 = rng.random(count, np.float32), rng.random(count, np.float32)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    t = scene.triangle_vertices[tri]
    pos = t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])
    albedo = np.asarray(scene.material_albedo, np.float32)[scene.triangle_material[tri]]
    return Receivers(pos.astype(np.float32), scene.triangle_normals[tri, 0], albedo)


def rss_mib() -> float:
    """Peak resident set of this process so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def child(args) -> dict:
    """One size: build, bake once, report (run in its own process)."""
    scene = room_scene()
    rec = random_receivers(scene, args.child)
    settings = BakeSettings(surfel_budget=args.surfel_budget, bounces=args.bounces,
                            traversal=args.traversal, max_solid_angle=args.max_solid_angle,
                            raster_resolution=args.raster_resolution)
    rt = get_runtime(args.device)
    host_before = rss_mib()
    rt.reset_peak()
    t0 = time.perf_counter()
    result = bake(scene, rec, settings, runtime=rt)
    seconds = time.perf_counter() - t0
    stats = result.stats
    return dict(receivers=rec.count, triangles=scene.triangle_count, surfels=stats["surfels"],
                nodes=stats["nodes"], device=stats["device"], seconds=seconds,
                receivers_per_s=rec.count / seconds, stage_seconds=stats["seconds"],
                host_before_mib=host_before, host_peak_mib=rss_mib(),
                device_peak_mib=rt.device_bytes_peak / 2**20,
                device_after_mib=rt.device_bytes / 2**20,
                device_budget_mib=rt.memory_budget / 2**20,
                device_max_alloc_mib=rt.info.max_alloc_bytes / 2**20,
                mean_value=float(result.rgb.mean()))


def table(rows: list[dict]) -> str:
    head = ("| receivers | surfels | host before bake | host peak | device peak | seconds "
            "| receivers / s |\n|---:|---:|---:|---:|---:|---:|---:|")
    lines = [head]
    for r in rows:
        lines.append(f"| {r['receivers']:,} | {r['surfels']:,} | {r['host_before_mib']:,.0f} MiB "
                     f"| {r['host_peak_mib']:,.0f} MiB | {r['device_peak_mib']:,.1f} MiB "
                     f"| {r['seconds']:.1f} | {r['receivers_per_s']:,.0f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000000,5000000")
    parser.add_argument("--surfel-budget", type=int, default=100_000)
    parser.add_argument("--bounces", type=int, default=1)
    parser.add_argument("--max-solid-angle", type=float, default=0.1)
    parser.add_argument("--raster-resolution", type=int, default=6)
    parser.add_argument("--traversal", default="auto")
    parser.add_argument("--device", default=None)
    parser.add_argument("--json", default=str(ROOT / "out" / "bench_memory.json"))
    parser.add_argument("--child", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args)), flush=True)
        return
    rows = []
    t0 = time.perf_counter()
    for size in (int(s) for s in args.sizes.split(",")):
        cmd = [sys.executable, __file__, "--child", str(size), "--surfel-budget",
               str(args.surfel_budget), "--bounces", str(args.bounces), "--max-solid-angle",
               str(args.max_solid_angle), "--raster-resolution", str(args.raster_resolution),
               "--traversal", args.traversal] + (["--device", args.device] if args.device else [])
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode:
            sys.exit(f"size {size} failed:\n{proc.stderr}")
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(f"{size:>9,} receivers: {row['seconds']:.1f} s, host peak "
              f"{row['host_peak_mib']:,.0f} MiB, device peak {row['device_peak_mib']:.1f} MiB "
              f"({row['stage_seconds']})", flush=True)
    text = table(rows)
    info = dict(device=rows[0]["device"] if rows else None, machine=platform.processor()
                or platform.machine(), python=platform.python_version(),
                date=time.strftime("%Y-%m-%d"), total_seconds=time.perf_counter() - t0,
                settings=dict(surfel_budget=args.surfel_budget, bounces=args.bounces,
                              max_solid_angle=args.max_solid_angle,
                              raster_resolution=args.raster_resolution,
                              traversal=args.traversal, passes="indirect"))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(**info, rows=rows, table=text), indent=1))
    print(f"\n{info['device']}, {info['date']}, surfel budget {args.surfel_budget}, "
          f"{args.bounces} bounce(s), max solid angle {args.max_solid_angle}, raster "
          f"{args.raster_resolution}, traversal {args.traversal}, total "
          f"{info['total_seconds']:.0f} s\n{text}\n(json: {out})")


if __name__ == "__main__":
    main()
