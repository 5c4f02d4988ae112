"""Texel receivers and margin for the image target, on a 200k-triangle mesh, in one run.

    .venv/bin/python tests/bench/bench_texels.py [--size 4096] [--triangles 200000]
        [--margin 16] [--device [ID]] [--json out/bench_texels.json]

The mesh is a torus of about `--triangles` triangles whose UV map is its (u, v) parameter
domain cut into 4 x 4 islands (so island borders, conservative texels and margin all occur),
packed into the unit square with a gap between islands. Stages, each timed alone:
`rasterize_uv` (which texel belongs to which triangle, conservative at borders),
`texel_receivers` (world positions and smooth normals per texel) and `extend_margin`. The
total is what the image target spends on texels before the gather (and the margin after it).
`--device` (optionally an OpenCL device id or name part; default the best device) also times
the device path of each stage (addon/core/texels_device.py: transfers included, kernels built
before the clock starts), prints both columns and their ratio, and checks that the two agree.
Prints a table and writes JSON. No bpy: runs anywhere numpy does.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from addon.core.texels import extend_margin, rasterize_uv, texel_receivers  # noqa: E402
from addon.core.texels_device import (  # noqa: E402
    extend_margin_device,
    rasterize_uv_device,
    texel_receivers_device,
)

ISLANDS = 4    # per parameter axis
GAP = 0.01     # UV space between islands


def torus(triangles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions (T, 3, 3), smooth normals (T, 3, 3), UVs (T, 3, 2)) of a torus."""
    n = int(np.sqrt(triangles / 2.0))
    n -= n % ISLANDS
    s = np.arange(n + 1) / n
    su, sv = np.meshgrid(s, s, indexing="ij")
    a, b = 2 * np.pi * su, 2 * np.pi * sv
    big, small = 1.0, 0.35
    pos = np.stack([(big + small * np.cos(b)) * np.cos(a), (big + small * np.cos(b)) * np.sin(a),
                    small * np.sin(b)], axis=-1)
    nrm = np.stack([np.cos(b) * np.cos(a), np.cos(b) * np.sin(a), np.sin(b)], axis=-1)
    # Islands: each ISLANDS x ISLANDS block of the parameter square, shrunk into its cell.
    cell = 1.0 / ISLANDS
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    quads = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
    block_u = np.minimum(i * ISLANDS // n, ISLANDS - 1)
    block_v = np.minimum(j * ISLANDS // n, ISLANDS - 1)

    def uv_of(ci, cj):
        local_u = su[ci, cj] * ISLANDS - block_u
        local_v = sv[ci, cj] * ISLANDS - block_v
        return np.stack([(block_u + GAP / cell + local_u * (1 - 2 * GAP / cell)) * cell,
                         (block_v + GAP / cell + local_v * (1 - 2 * GAP / cell)) * cell], -1)

    tri_pos, tri_nrm, tri_uv = [], [], []
    for k in ((0, 1, 2), (0, 2, 3)):
        corners = [quads[c] for c in k]
        tri_pos.append(np.stack([pos[ci, cj] for ci, cj in corners], axis=2).reshape(-1, 3, 3))
        tri_nrm.append(np.stack([nrm[ci, cj] for ci, cj in corners], axis=2).reshape(-1, 3, 3))
        tri_uv.append(np.stack([uv_of(ci, cj) for ci, cj in corners], axis=2).reshape(-1, 3, 2))
    return np.concatenate(tri_pos), np.concatenate(tri_nrm), np.concatenate(tri_uv)


def run_stages(uv, position, normal, size: int, margin: int, rt=None) -> tuple[dict, tuple]:
    """Seconds per stage of one pass (numpy, or the device path on `rt`) and its outputs."""
    times = {}
    t = time.perf_counter()
    coverage = rasterize_uv(uv, size) if rt is None else rasterize_uv_device(rt, uv, size)
    times["rasterize_uv"] = time.perf_counter() - t
    t = time.perf_counter()
    receivers = (texel_receivers(coverage, position, normal) if rt is None
                 else texel_receivers_device(rt, coverage, position, normal))
    times["texel_receivers"] = time.perf_counter() - t
    values = np.zeros((size * size, 3), np.float32)
    values[coverage.texel] = receivers.normal * 0.5 + 0.5
    values, filled = values.reshape(size, size, 3), coverage.mask()
    t = time.perf_counter()
    grown = (extend_margin(values, filled, margin) if rt is None
             else extend_margin_device(rt, values, filled, margin))
    times["extend_margin"] = time.perf_counter() - t
    times["total"] = sum(times.values())
    return times, (coverage, receivers, grown)


def agree(host: tuple, device: tuple) -> dict:
    """How the device path's outputs compare with numpy's."""
    a, b = host[0], device[0]
    same = (a.count == b.count and np.array_equal(a.texel, b.texel)
            and np.array_equal(a.triangle, b.triangle)
            and np.array_equal(a.center_covered, b.center_covered)
            and a.overlap_texels == b.overlap_texels)
    out = {"coverage_identical": bool(same),
           "bary_max_diff": float(np.abs(a.bary - b.bary).max()) if same and a.count else 0.0}
    if same:
        out["position_max_diff"] = float(np.abs(host[1].position - device[1].position).max())
        out["normal_max_diff"] = float(np.abs(host[1].normal - device[1].normal).max())
    out["margin_max_diff"] = float(np.abs(host[2] - device[2]).max())
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=4096)
    parser.add_argument("--triangles", type=int, default=200_000)
    parser.add_argument("--margin", type=int, default=16)
    parser.add_argument("--repeat", type=int, default=2, help="best of this many runs")
    parser.add_argument("--device", nargs="?", const="AUTO", default=None,
                        help="also time the OpenCL path (optionally: a device id or name part)")
    parser.add_argument("--json", type=Path, default=REPO / "out" / "bench_texels.json")
    args = parser.parse_args(argv)

    position, normal, uv = torus(args.triangles)
    rt = None
    if args.device is not None:
        from addon.core.cl_runtime import get_runtime

        rt = get_runtime(None if args.device == "AUTO" else args.device)
        run_stages(uv[:64], position[:64], normal[:64], 64, 2, rt)  # build the kernels
    best: dict[str, float] = {}
    best_device: dict[str, float] = {}
    for _ in range(args.repeat):
        times, host = run_stages(uv, position, normal, args.size, args.margin)
        best = {k: min(v, best.get(k, np.inf)) for k, v in times.items()}
        if rt is not None:
            times, device = run_stages(uv, position, normal, args.size, args.margin, rt)
            best_device = {k: min(v, best_device.get(k, np.inf)) for k, v in times.items()}
    coverage, _, grown = host
    margin_texels = int(np.count_nonzero(grown.reshape(-1, 3).any(axis=1)) - coverage.count)
    print(f"texels: {position.shape[0]} triangles into {args.size} x {args.size}, margin "
          f"{args.margin} (best of {args.repeat})")
    print(f"  covered texels {coverage.count} ({np.count_nonzero(~coverage.center_covered)} "
          f"only touched: island borders), margin texels {margin_texels}, overlaps "
          f"{coverage.overlap_texels}")
    result = {"size": args.size, "triangles": int(position.shape[0]), "margin": args.margin,
              "covered_texels": coverage.count,
              "border_texels": int(np.count_nonzero(~coverage.center_covered)),
              "margin_texels": margin_texels, "seconds": best,
              "machine": platform.processor() or platform.machine(),
              "date": time.strftime("%Y-%m-%d")}
    if rt is None:
        print(f"  {'stage':18s} {'seconds':>8s}")
        for key, value in best.items():
            print(f"  {key:18s} {value:8.2f}")
    else:
        print(f"  device: {rt.info.label}")
        print(f"  {'stage':18s} {'numpy s':>8s} {'device s':>9s} {'numpy/device':>13s}")
        for key, value in best.items():
            print(f"  {key:18s} {value:8.3f} {best_device[key]:9.3f} "
                  f"{value / max(best_device[key], 1e-9):12.1f}x")
        check = agree(host, device)
        print("  agreement: " + ", ".join(f"{k} {v}" for k, v in check.items()))
        result.update({"device": rt.info.label, "device_seconds": best_device,
                       "speedup": {k: best[k] / max(best_device[k], 1e-9) for k in best},
                       "agreement": check})
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
