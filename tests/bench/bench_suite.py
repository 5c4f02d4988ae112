"""The accuracy suite: pbgi's bake next to Cycles' at equal error, every suite scene, one run.

    .venv/bin/python tests/bench/bench_suite.py [NAMES ...] [--samples 4,16,64,256]
        [--json out/bench_suite.json]

For each suite reference (tests/blender/suite.py; default: all, and the AO references of
`suite_eval.AO_REFERENCES`, which both bake with Cycles' AO bake instead), pbgi bakes the scene with
`bpy.ops.pbgi.bake()` at the default settings and the reference's passes and bounces (the time
is the operator call: extraction, engine, write-back; the fastest of `--repeat` bakes, as the
first builds or loads the kernels), and Cycles bakes the same Diffuse pass at
each of `--samples` (`render_cycles.bake_diffuse`, the reference settings of
`scenes.set_cycles`, a seed the references do not use; the time is the bake operator). Errors
are relative RMSE over all corners against the committed reference. The table gives, per scene,
pbgi's error and seconds, Cycles' error at each sample count, and the seconds Cycles needs for
pbgi's error (log-log interpolation, the reference's noise taken out; `bench_cornell.py`), with
the speedup pbgi / Cycles at equal error. Not a pytest test.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
for path in (REPO, REPO / "tests" / "blender", REPO / "tests" / "reference", HERE):
    sys.path.insert(0, str(path))

import bpy  # noqa: E402, I001
import numpy as np  # noqa: E402

import bench_cornell  # noqa: E402
import refdata  # noqa: E402
import render_cycles  # noqa: E402
import scenes  # noqa: E402
import suite  # noqa: E402
import suite_eval  # noqa: E402

CYCLES_SEED = 11  # the references use seeds 1 to 4


def run_scene(name: str, samples_list: tuple[int, ...], repeat: int = 2) -> dict:
    ref = refdata.load(name)
    reference = {o: ref.mean(o) for o in ref.objects}
    pbgi_seconds = np.inf
    for _ in range(max(repeat, 1)):  # the fastest of `repeat` bakes (the first builds kernels)
        objects = suite_eval.build(ref)
        values, seconds = suite_eval.pbgi_bake(objects, **suite_eval.reference_settings(ref))
        pbgi_seconds = min(pbgi_seconds, seconds)
    pbgi = {"method": "pbgi", "samples": None, "seconds": pbgi_seconds,
            "rmse": refdata.relative_rmse(values, ref), "noise_floor": refdata.noise_floor(ref)}
    rows = [pbgi]
    for samples in samples_list:
        objects = suite_eval.build(ref)
        baked = [o for o in objects if o.name in reference]
        scenes.set_cycles(bpy.context.scene, samples, CYCLES_SEED, int(ref.meta["bounces"]))
        ao = ref.meta.get("bake_type") == "AO"
        cyc, seconds = render_cycles.bake_diffuse(
            baked, () if ao else tuple(ref.meta["pass_filter"]),
            bake_type="AO" if ao else "DIFFUSE")
        rows.append({"method": "Cycles", "samples": samples, "seconds": seconds,
                     "rmse": refdata.relative_rmse(
                         {k: v.astype(np.float64) for k, v in cyc.items()}, ref)})
    return {"name": name, "rows": rows, "estimate": bench_cornell._matching_estimate(rows, pbgi)}


def exported_table(export_dir: Path, baked_dir: Path, cpu_json: Path) -> str:
    """Errors of bakes made by `bake_exported.py` (RGB per receiver in `baked_dir`, corner maps
    in `export_dir`) against the references, next to their seconds and to the seconds Cycles
    needs for that error on this machine (interpolated from `cpu_json`, a bench_suite run)."""
    timing = {r["name"]: r for r in json.loads((baked_dir / "bake_exported.json").read_text())}
    cpu = {r["name"]: r for r in json.loads(cpu_json.read_text())["results"]}
    lines = [f"{'scene':24s} {'error':>7s} {'seconds':>8s} {'Cycles s @ err':>14s} "
             f"{'speedup':>8s}  device"]
    for name, row in timing.items():
        ref = refdata.load(name)
        rgb = np.load(baked_dir / f"{name}.rgb.npy")
        per_corner = baked_dir / f"{name}.corner_rgb.npy"
        corner_rgb = np.load(per_corner) if per_corner.exists() else None
        with np.load(export_dir / f"{name}.job.npz", allow_pickle=False) as f:
            slices = json.loads(str(f["slices"]))
            values, first = {}, 0
            for k, (obj, start, stop) in enumerate(slices):
                corner_map = f[f"corner_receiver_{k}"]
                # Values per corner where the bake had the corners (in slice order), else
                # each corner's receiver's.
                values[obj] = (rgb[start:stop][corner_map] if corner_rgb is None
                               else corner_rgb[first:first + corner_map.shape[0]])
                first += corner_map.shape[0]
        rmse = refdata.relative_rmse(values, ref)
        est = bench_cornell._matching_estimate(
            cpu[name]["rows"], {"rmse": rmse, "noise_floor": refdata.noise_floor(ref),
                                "seconds": row["seconds"]}) if name in cpu else None
        tail = (f"{est['seconds']:14.2f} {bench_cornell._times(est['speedup']):>8s}" if est
                else " " * 23)
        lines.append(f"{name:24s} {rmse:7.2%} {row['seconds']:8.3f} {tail}  {row['device']}")
    return "\n".join(lines)


def format_table(results: list[dict]) -> str:
    samples = [r["samples"] for r in results[0]["rows"][1:]] if results else []
    head = (f"{'scene':24s} {'pbgi err':>8s} {'pbgi s':>7s} "
            + " ".join(f"{'C' + str(s):>8s}" for s in samples)
            + f" {'C s @ pbgi err':>14s} {'speedup':>8s}")
    lines = [head]
    for res in results:
        pbgi, cyc = res["rows"][0], res["rows"][1:]
        est = res["estimate"]
        tail = (f"{est['seconds']:14.2f} {bench_cornell._times(est['speedup']):>8s}"
                + (" (extrapolated)" if est["extrapolated"] else "")) if est else " " * 23
        lines.append(f"{res['name']:24s} {pbgi['rmse']:8.2%} {pbgi['seconds']:7.2f} "
                     + " ".join(f"{r['rmse']:8.2%}" for r in cyc) + f" {tail}")
    lines.append("Cycles columns: relative RMSE at that many samples (its seconds are in the "
                 "JSON); speedup = Cycles seconds at pbgi's error / pbgi seconds.")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", help="suite references (default: all, and the "
                                                 "AO references)")
    parser.add_argument("--samples", default="4,16,64,256",
                        help="Cycles sample counts, comma-separated")
    parser.add_argument("--json", default=str(REPO / "out" / "bench_suite.json"))
    parser.add_argument("--repeat", type=int, default=2,
                        help="pbgi bakes per scene; the fastest is reported (the first "
                             "builds or loads the kernels)")
    parser.add_argument("--exported", type=Path, metavar="DIR",
                        help="instead: score bake_exported.py's output in DIR (corner maps from "
                             "--export-dir, Cycles' times from --cpu-json)")
    parser.add_argument("--export-dir", type=Path, default=REPO / "out" / "suite_export")
    parser.add_argument("--cpu-json", type=Path,
                        default=HERE / "results" / "pocl_suite.json")
    args = parser.parse_args(argv)
    if args.exported is not None:
        print(exported_table(args.export_dir, args.exported, args.cpu_json))
        return 0
    samples = tuple(int(s) for s in args.samples.split(","))
    suite_eval.ensure_registered()
    started = time.perf_counter()
    names = args.names or [*suite.SUITE, *suite_eval.AO_REFERENCES]
    results = [run_scene(name, samples, args.repeat) for name in names]
    table = format_table(results)
    print(table)
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"results": results, "table": table,
                               "machine": {"platform": platform.platform(),
                                           "cpus": os.cpu_count()},
                               "seconds": time.perf_counter() - started}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
