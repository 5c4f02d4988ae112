"""Cornell box benchmark: pbgi's bake next to Cycles at 16, 64, 256 and 1024 samples, one run.

    .venv/bin/python tests/bench/bench_cornell.py [--bounces 1] [--json out/bench_cornell.json]

pbgi bakes `sample_blends/cornell_box.blend` with `bpy.ops.pbgi.bake()` at the default
`scene.pbgi` settings (indirect pass, `--bounces`); the time is the whole operator call
(extraction, engine, write-back), and the engine's stages come from its bake report. Cycles
bakes the same indirect Diffuse pass (`render_cycles.bake_diffuse`, the reference settings of
`scenes.set_cycles`, `diffuse_bounces = --bounces`, a seed the references do not use); its time
is the bake operator call. Errors are relative RMSE over all corners against the committed
`cornell_indirect_b<n>_hq` reference (2 x 8192 samples; its own noise floor is printed), with
the 2 x 2048-sample `cornell_indirect_b<n>` one as a second column. Not a pytest test.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
for path in (REPO, REPO / "tests" / "blender", REPO / "tests" / "reference"):
    sys.path.insert(0, str(path))

import bpy  # noqa: E402, I001
import numpy as np  # noqa: E402

import addon  # noqa: E402
import refdata  # noqa: E402
import render_cycles  # noqa: E402
from readback import attribute_rgba  # noqa: E402
import scenes  # noqa: E402
from addon.blender import operators, properties  # noqa: E402

CYCLES_SAMPLES = (16, 64, 256, 1024)
CYCLES_SEED = 11  # the references use seeds 1 to 4


def _read(objects, name):
    out = {}
    for obj in objects:
        out[obj.name] = attribute_rgba(obj.data.color_attributes[name])[:, :3].astype(
            np.float64)
    return out


def bake_pbgi(bounces):
    """(values, seconds of bpy.ops.pbgi.bake(), BakeReport) at default settings."""
    objects = scenes.cornell_box()
    scene = bpy.context.scene
    for name in properties.SETTING_NAMES:
        scene.pbgi.property_unset(name)
    scene.pbgi.bounces = bounces
    seen = []
    real = operators.bake_scene

    def recording(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return seen[-1]

    operators.bake_scene = recording
    try:
        start = time.perf_counter()
        result = bpy.ops.pbgi.bake()
        seconds = time.perf_counter() - start
    finally:
        operators.bake_scene = real
    if result != {"FINISHED"}:
        raise RuntimeError(f"pbgi bake returned {result}")
    values = _read(objects, scene.pbgi.attribute_name)
    return values, seconds, seen[-1], properties.snapshot(scene.pbgi)


def bake_cycles(bounces, samples):
    """(values, seconds of the Cycles bake operator) for the indirect Diffuse pass."""
    objects = scenes.cornell_box()
    scenes.set_cycles(bpy.context.scene, samples, CYCLES_SEED, bounces)
    values, seconds = render_cycles.bake_diffuse(objects, ("INDIRECT",))
    return {k: v.astype(np.float64) for k, v in values.items()}, seconds


def _speedup(row, pbgi):
    """Cycles seconds / pbgi seconds where this Cycles run's error is equal or worse."""
    if row["method"] == "pbgi" or row["rmse"] < pbgi["rmse"]:
        return None
    return row["seconds"] / pbgi["seconds"]


def _matching_estimate(rows, pbgi):
    """Samples and seconds Cycles would need for pbgi's error: log-log interpolation between
    the two Cycles runs that bracket it (the nearest two when none does: extrapolated), with
    the reference's own noise taken out (error^2 = true error^2 + floor^2)."""
    runs = sorted((r for r in rows if r["method"] == "Cycles"), key=lambda r: r["samples"])
    floor = pbgi["noise_floor"]

    def true_error(rmse):
        return math.sqrt(max(rmse ** 2 - floor ** 2, 1e-30))

    if len(runs) < 2:
        return None
    target = true_error(pbgi["rmse"])
    pairs = list(zip(runs, runs[1:]))
    lo, hi = next(((a, b) for a, b in pairs
                   if true_error(a["rmse"]) >= target >= true_error(b["rmse"])),
                  pairs[0] if target > true_error(runs[0]["rmse"]) else pairs[-1])
    ea, eb = true_error(lo["rmse"]), true_error(hi["rmse"])
    if ea <= eb:
        return None
    u = math.log(ea / target) / math.log(ea / eb)  # 0 at lo, 1 at hi
    samples = lo["samples"] * (hi["samples"] / lo["samples"]) ** u
    seconds = lo["seconds"] * (hi["seconds"] / lo["seconds"]) ** u
    return {"samples": samples, "seconds": seconds, "speedup": seconds / pbgi["seconds"],
            "between": [lo["samples"], hi["samples"]], "extrapolated": not 0.0 <= u <= 1.0}


def _times(ratio):
    return f"{ratio:.1f}x" if ratio >= 1.0 else f"{ratio:.2f}x"


def format_table(result):
    rows, pbgi = result["rows"], result["rows"][0]
    ref, ref2 = result["reference"], result["reference_2048"]
    lines = [f"Cornell box, indirect pass, {result['bounces']} bounce(s); errors: relative RMSE "
             f"vs {ref} (noise floor {result['noise_floor']:.2%}) and vs {ref2} "
             f"(floor {result['noise_floor_2048']:.2%})",
             f"{'method':8s} {'samples':>8s} {'seconds':>9s} {'rel RMSE':>9s} "
             f"{'vs 2x2048':>9s} {'speedup':>8s}"]
    for row in rows:
        samples = "-" if row["samples"] is None else str(row["samples"])
        speedup = "-" if row["speedup"] is None else _times(row["speedup"])
        lines.append(f"{row['method']:8s} {samples:>8s} {row['seconds']:9.2f} "
                     f"{row['rmse']:9.2%} {row['rmse_2048']:9.2%} {speedup:>8s}")
    lines.append("speedup: Cycles seconds / pbgi seconds, for Cycles runs whose error is equal "
                 "or worse than pbgi's")
    est = result["cycles_to_match"]
    if est:
        how = "extrapolated" if est["extrapolated"] else "interpolated"
        lines.append(f"Cycles at pbgi's error ({how} log-log between {est['between'][0]} and "
                     f"{est['between'][1]} samples): ~{est['samples']:.0f} samples, "
                     f"~{est['seconds']:.1f} s, speedup ~{_times(est['speedup'])}")
    stages = ", ".join(f"{k} {v:.2f} s" for k, v in pbgi["stages"].items())
    lines.append(f"pbgi: {pbgi['surfels']} surfels, {pbgi['receivers']} receivers on "
                 f"{pbgi['device']}; engine stages: {stages}")
    return "\n".join(lines)


def run(bounces, samples_list=CYCLES_SAMPLES):
    ref_name, ref2_name = f"cornell_indirect_b{bounces}_hq", f"cornell_indirect_b{bounces}"
    ref, ref2 = refdata.load(ref_name), refdata.load(ref2_name)
    values, seconds, report, settings = bake_pbgi(bounces)
    stats = report.stats
    pbgi = {"method": "pbgi", "samples": None, "seconds": seconds,
            "rmse": refdata.relative_rmse(values, ref),
            "rmse_2048": refdata.relative_rmse(values, ref2),
            "noise_floor": refdata.noise_floor(ref),
            "report_seconds": report.seconds, "stages": dict(stats.get("seconds", {})),
            "surfels": stats.get("surfels"), "receivers": stats.get("receivers"),
            "device": stats.get("device")}
    print(f"pbgi: {seconds:.2f} s, rel RMSE {pbgi['rmse']:.2%}", flush=True)
    rows = [pbgi]
    for samples in samples_list:
        values, seconds = bake_cycles(bounces, samples)
        rows.append({"method": "Cycles", "samples": samples, "seconds": seconds,
                     "rmse": refdata.relative_rmse(values, ref),
                     "rmse_2048": refdata.relative_rmse(values, ref2)})
        print(f"Cycles {samples}: {seconds:.2f} s, rel RMSE {rows[-1]['rmse']:.2%}", flush=True)
    for row in rows:
        row["speedup"] = _speedup(row, pbgi)
    return {
        "scene": "sample_blends/cornell_box.blend",
        "bounces": bounces,
        "reference": ref_name, "reference_samples": ref.samples(),
        "noise_floor": refdata.noise_floor(ref),
        "reference_2048": ref2_name, "noise_floor_2048": refdata.noise_floor(ref2),
        "rows": rows,
        "cycles_to_match": _matching_estimate(rows, pbgi),
        "pbgi_settings": settings,
        "cycles_settings": render_cycles.cycles_meta(bpy.context.scene),
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count(), "blender": bpy.app.version_string},
        "unix_time": time.time(),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bounces", type=int, default=1, choices=range(1, 9), metavar="N",
                        help="diffuse bounces (1..8; the references exist for 1 and 4)")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH",
                        help="where to write the results (default out/bench_cornell_b<N>.json)")
    parser.add_argument("--samples", type=int, nargs="+", default=list(CYCLES_SAMPLES),
                        help="Cycles sample counts (default: 16 64 256 1024)")
    args = parser.parse_args(argv)
    addon.register()
    result = run(args.bounces, args.samples)
    table = format_table(result)
    print(table)
    path = args.json or REPO / "out" / f"bench_cornell_b{args.bounces}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    result["table"] = table
    path.write_text(json.dumps(result, indent=2, default=_json_default) + "\n")
    print(f"wrote {path}")
    return 0


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value)


if __name__ == "__main__":
    sys.exit(main())
