"""Export a .blend's scene arrays to .npz for benchmarks on machines without bpy.

    .venv/bin/python tests/bench/export_scene.py sample_blends/cornell_box.blend \
        tests/bench/data/cornell_box.npz
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def main(blend: str, out: str) -> None:
    import bpy

    import addon
    from addon.blender.extract import extract_scene

    bpy.ops.wm.open_mainfile(filepath=str(Path(blend).resolve()))
    addon.register()
    extraction = extract_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    extraction.scene.save_npz(out)
    origin = ",".join(f"{c:.6g}" for c in extraction.origin)
    print(f"wrote {out}: {extraction.scene.triangle_count} triangles, "
          f"{extraction.scene.lights.count} lights, origin {origin} (subtracted from every "
          f"position: gather_vs_raytrace.py --origin={origin})")


if __name__ == "__main__":
    main(*sys.argv[1:3])
