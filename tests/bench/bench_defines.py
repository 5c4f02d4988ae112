"""The interior of `bench_bake.py` baked once per variant of the kernels' -D options, on one
device: an A/B of a kernel change without two source trees (variants the source keeps behind
`#if`), or of the same options in two trees run one after the other.

    python tests/bench/bench_defines.py DEVICE '{}' '{"SUBS": 1}' [--bounces 3] [--subdivide 2]

Each variant is a JSON object merged over `gather_rules.kernel_defines()` (the rule constants'
one home; a variant only overrides them for this run). Prints, per variant and scene
(`interior` at `--bounces`, `interior_ao`), the best of two bakes: wall seconds and device
seconds per stage (OpenCL profiling).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))
sys.path.insert(0, str(HERE))

import addon.core.gather as gather_module  # noqa: E402
import bench_bake  # noqa: E402
from addon.core.cl_runtime import Runtime  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("device", help="device id or name part")
    parser.add_argument("variants", nargs="+", help="JSON objects of -D options")
    parser.add_argument("--bounces", type=int, default=3)
    parser.add_argument("--subdivide", type=int, default=2)
    args = parser.parse_args(argv)
    rt = Runtime(args.device, profile=True)
    print(f"device: {rt.info.label}", flush=True)
    jobs = bench_bake.jobs(["interior", "interior_ao"], args)
    original = gather_module.kernel_defines
    try:
        for spec in args.variants:
            override = json.loads(spec)
            gather_module.kernel_defines = lambda o=override: {**original(), **o}
            for job in jobs:
                if job.settings.bake_type != "ao":
                    job = job.with_settings(replace(job.settings, bounces=args.bounces))
                best = min((bench_bake.run_once(job, rt) for _ in range(2)),
                           key=lambda r: r["total"])
                device = {k: round(v, 3) for k, v in best["device_by_stage"].items() if v > 0.01}
                print(f"{spec} {job.name} total {best['total']:.3f} device {device}", flush=True)
    finally:
        gather_module.kernel_defines = original
    return 0


if __name__ == "__main__":
    sys.exit(main())
