"""Cornell box into 256 x 256 textures: pbgi's image bake next to Cycles' texture bake, one run.

    .venv/bin/python tests/bench/bench_cornell_texture.py [--samples 16 64 256]
        [--json out/bench_cornell_texture.json]

pbgi bakes every object of `sample_blends/cornell_box.blend` into its own 256 x 256 image
(`bake_scene`, default settings, indirect pass, 1 bounce, margin 0; the time is the whole call:
extraction, texels, engine, images). Cycles bakes the same indirect Diffuse pass into the same
images, one object at a time (`render_cycles.bake_diffuse_texture`, the reference settings of
`scenes.set_cycles`, a seed the references do not use); its time is the sum of its bake
operator calls. Errors are relative RMSE over the texels Cycles' reference covers, against the
committed `cornell_texture_b1` (2 x 2048 samples; its noise floor is printed and taken out of
the equal-error estimate, as in bench_cornell.py). Not a pytest test.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
for path in (REPO, REPO / "tests" / "blender", REPO / "tests" / "reference", HERE):
    sys.path.insert(0, str(path))

import bpy  # noqa: E402, I001
import numpy as np  # noqa: E402

import addon  # noqa: E402
import bench_cornell  # noqa: E402
import refdata  # noqa: E402
import render_cycles  # noqa: E402
from readback import image_rgba  # noqa: E402
import scenes  # noqa: E402
from addon.blender.bake_scene import bake_scene  # noqa: E402

SIZE = 256
SEED = 11


def _error(images: dict, ref) -> float:
    num = den = 0.0
    for name in scenes.CORNELL_OBJECTS:
        mask = ref.arrays[f"{name}/mask"]
        cy = 0.5 * (ref.arrays[f"{name}/a"].astype(np.float64)
                    + ref.arrays[f"{name}/b"].astype(np.float64))
        num += float(((images[name][mask] - cy[mask]) ** 2).sum())
        den += float((cy[mask] ** 2).sum())
    return math.sqrt(num / den)


def _noise_floor(ref) -> float:
    num = den = 0.0
    for name in scenes.CORNELL_OBJECTS:
        mask = ref.arrays[f"{name}/mask"]
        a = ref.arrays[f"{name}/a"].astype(np.float64)[mask]
        b = ref.arrays[f"{name}/b"].astype(np.float64)[mask]
        num += float(((a - b) ** 2).sum()) / 4
        den += float((0.25 * (a + b) ** 2).sum())
    return math.sqrt(num / den)


def bake_pbgi(folder: str):
    scenes.cornell_box()
    start = time.perf_counter()
    report = bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                        {"target": "IMAGE_TEXTURES", "image_size": SIZE, "margin": 0},
                        image_folder=folder)
    seconds = time.perf_counter() - start
    images = {}
    for name in scenes.CORNELL_OBJECTS:
        images[name] = image_rgba(bpy.data.images[f"{name}_PBGI"])[..., :3].astype(np.float64)
    return images, seconds, report


def bake_cycles(samples: int):
    objects = scenes.cornell_box()
    scenes.set_cycles(bpy.context.scene, samples, SEED, 1)
    out, seconds = render_cycles.bake_diffuse_texture(objects, ("INDIRECT",), SIZE)
    return {k: v[..., :3].astype(np.float64) for k, v in out.items()}, seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, nargs="+", default=[16, 64, 256])
    parser.add_argument("--json", type=Path, default=REPO / "out" / "bench_cornell_texture.json")
    args = parser.parse_args(argv)
    addon.register()
    ref = refdata.load("cornell_texture_b1")
    floor = _noise_floor(ref)
    with tempfile.TemporaryDirectory() as folder:
        images, seconds, report = bake_pbgi(folder)
    pbgi = {"method": "pbgi", "samples": None, "seconds": seconds, "rmse": _error(images, ref),
            "noise_floor": floor, "receivers": report.stats.get("receivers"),
            "stages": report.stats.get("seconds", {}), "device": report.stats.get("device")}
    print(f"pbgi: {seconds:.1f} s, rel RMSE {pbgi['rmse']:.2%}", flush=True)
    rows = [pbgi]
    for samples in args.samples:
        images, seconds = bake_cycles(samples)
        rows.append({"method": "Cycles", "samples": samples, "seconds": seconds,
                     "rmse": _error(images, ref)})
        print(f"Cycles {samples}: {seconds:.1f} s, rel RMSE {rows[-1]['rmse']:.2%}", flush=True)
    est = bench_cornell._matching_estimate(rows, pbgi)
    print(f"\nCornell box, 7 objects x {SIZE}^2 texels, indirect, 1 bounce; relative RMSE over "
          f"covered texels vs cornell_texture_b1 (noise floor {floor:.2%})")
    print(f"{'method':8s} {'samples':>8s} {'seconds':>9s} {'rel RMSE':>9s}")
    for row in rows:
        samples = "-" if row["samples"] is None else str(row["samples"])
        print(f"{row['method']:8s} {samples:>8s} {row['seconds']:9.1f} {row['rmse']:9.2%}")
    if est:
        how = "extrapolated" if est["extrapolated"] else "interpolated"
        print(f"Cycles at pbgi's error ({how} log-log between {est['between'][0]} and "
              f"{est['between'][1]} samples): ~{est['samples']:.0f} samples, "
              f"~{est['seconds']:.0f} s, speedup ~{est['speedup']:.1f}x")
    print(f"pbgi: {pbgi['receivers']} texel receivers on {pbgi['device']}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"rows": rows, "cycles_to_match": est,
                                     "unix_time": time.time()}, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
