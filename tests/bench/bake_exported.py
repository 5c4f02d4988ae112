"""Bake suite scenes exported by `export_suite.py` with the engine core alone (no bpy), on one
OpenCL device, timing every stage; writes each bake's RGB per receiver and a JSON summary.

    python tests/bench/bake_exported.py DATA_DIR OUT_DIR [--device NVIDIA] [NAMES ...]

Each scene is baked twice; the second bake's time is reported (the first builds the kernels).
Scenes exported with their corners are baked with them, as the add-on bakes vertex targets
(split at contact, feet), and their values per corner are written too.
Errors against the Cycles references are computed on the development machine
(`bench_suite.py --exported OUT_DIR`) from the RGB files, which keeps this script free of the
references and of bpy.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from addon.core.bake import bake  # noqa: E402
from addon.core.cl_runtime import get_runtime  # noqa: E402
from addon.core.receivers import ReceiverCorners  # noqa: E402
from addon.core.scene import Receivers, SceneArrays  # noqa: E402
from addon.core.settings import BakeSettings  # noqa: E402


def load(data: Path, name: str):
    scene = SceneArrays.load_npz(data / f"{name}.scene.npz")
    with np.load(data / f"{name}.job.npz", allow_pickle=False) as f:
        rec = Receivers(position=f["position"], normal=f["normal"], albedo=f["albedo"],
                        inset=f["inset"], geometric_normal=f["geometric_normal"])
        settings = BakeSettings(**json.loads(str(f["settings"])))
        corners = (ReceiverCorners(f["corner_receiver"], f["corner_inset"],
                                   f["corner_face_normal"])
                   if "corner_receiver" in f.files else None)
    return scene, rec, settings, corners


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("names", nargs="*")
    parser.add_argument("--device", default=None, help="device id or name part")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.names or sorted(p.name[:-len(".job.npz")] for p in args.data.glob("*.job.npz"))
    rt = get_runtime(args.device)
    rows = []
    for name in names:
        scene, rec, settings, corners = load(args.data, name)
        bake(scene, rec, settings, runtime=rt, corners=corners)  # kernels built, caches warm
        start = time.perf_counter()
        result = bake(scene, rec, settings, runtime=rt, corners=corners)
        seconds = time.perf_counter() - start
        np.save(args.out / f"{name}.rgb.npy", result.rgb)
        if result.corner_rgb is not None:
            np.save(args.out / f"{name}.corner_rgb.npy", result.corner_rgb)
        rows.append({"name": name, "seconds": seconds, "receivers": rec.count,
                     "surfels": result.stats["surfels"], "stages": result.stats["seconds"],
                     "device": rt.info.label})
        print(f"{name:24s} {seconds:7.3f} s  {rec.count:6d} receivers  "
              f"{result.stats['surfels']:7d} surfels", flush=True)
    (args.out / "bake_exported.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
