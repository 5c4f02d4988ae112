"""Export the accuracy suite's bakes (scene arrays, receivers, settings, the corner maps) to
.npz files for `bake_exported.py` on a machine without bpy (the GPU machine).

    .venv/bin/python tests/bench/export_suite.py OUT_DIR [NAMES ...]

Writes `<name>.scene.npz` (SceneArrays.save_npz) and `<name>.job.npz` (receivers: position,
normal, albedo, inset, geometric_normal; the vertex targets' corners, as the bake gets them;
settings as JSON; per baked object its receiver range and corner map) per suite reference
(default: all of tests/blender/suite.py's).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
for path in (REPO, REPO / "tests" / "blender", REPO / "tests" / "reference"):
    sys.path.insert(0, str(path))

import bpy  # noqa: E402, I001
import numpy as np  # noqa: E402

import refdata  # noqa: E402
import suite  # noqa: E402
import suite_eval  # noqa: E402
from addon.blender.bake_scene import build_receivers, prepare_bake  # noqa: E402


def export(name: str, out: Path) -> None:
    ref = refdata.load(name)
    suite_eval.build(ref)
    suite_eval.ensure_registered()
    job = prepare_bake(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                       suite_eval.reference_settings(ref))
    build_receivers(job)
    job.extraction.scene.save_npz(out / f"{name}.scene.npz")
    rec = job.receivers
    arrays = {k: getattr(rec, k) for k in ("position", "normal", "albedo", "inset",
                                           "geometric_normal")}
    if job.corners is not None:  # the split at contact and the feet need them
        arrays.update(corner_receiver=job.corners.corner_receiver,
                      corner_inset=job.corners.corner_inset,
                      corner_face_normal=job.corners.corner_face_normal)
    slices = []
    for k, s in enumerate(job.slices):
        slices.append([s.target.object_name, s.start, s.stop])
        arrays[f"corner_receiver_{k}"] = s.corner_receiver
    np.savez_compressed(out / f"{name}.job.npz", **arrays, slices=np.array(json.dumps(slices)),
                        settings=np.array(json.dumps(dataclasses.asdict(job.settings))))
    origin = ",".join(f"{c:.6g}" for c in job.extraction.origin)
    print(f"{name}: {rec.count} receivers, origin {origin} (gather_vs_raytrace.py "
          f"--origin={origin})")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for name in argv[1:] or [*suite.SUITE, *suite_eval.AO_REFERENCES]:
        export(name, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
