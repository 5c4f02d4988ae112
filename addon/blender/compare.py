"""pbgi against Cycles on the user's own scene: `python -m addon.cli compare SCENE.blend`.

How it works
------------
The scene is baked twice into per-corner color attributes of every mesh pbgi bakes: once by
pbgi (the scene's `scene.pbgi` settings, vertex target, CORNER domain) into `PBGI_Compare`,
once by Cycles' own Diffuse bake with the same passes (direct, indirect, color) and
`diffuse_bounces` = pbgi's bounces, `--samples` samples, no denoising, no clamping, into
`PBGI_Compare_Cycles`. `addon.core.compare` gives per object the mean ratio, the relative
RMSE and the worst corners; the signed error becomes a false-color attribute
`PBGI_Compare_Error` (blue: pbgi darker, white: equal, red: brighter, full color at 25%),
rendered to a PNG through the scene's camera. Cycles' own noise is part of the difference:
its relative noise falls as 1 / sqrt(samples), so compare at a few thousand samples.

Everything the comparison changes (render engine, Cycles and bake settings, active color
attributes, selection) is put back afterwards; the three attributes stay so the result can
be inspected, and the file on disk is untouched unless `--save` writes a copy.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import bpy
import numpy as np

from ..core.compare import Comparison, compare, error_colors
from ..core.errors import PbgiError
from .writeback import read_colors

PBGI_ATTRIBUTE = "PBGI_Compare"
CYCLES_ATTRIBUTE = "PBGI_Compare_Cycles"
ERROR_ATTRIBUTE = "PBGI_Compare_Error"


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"{prog} compare",
        description="Bake a scene with pbgi and with Cycles' Diffuse bake (same passes and "
                    "bounces), print a per-object error table and write a false-color error "
                    "attribute and a PNG of it.")
    parser.add_argument("file", metavar="SCENE.blend", type=Path)
    parser.add_argument("--samples", type=int, default=1024, metavar="N",
                        help="Cycles samples per corner (default 1024)")
    parser.add_argument("--bounces", type=int, metavar="N", help="override scene.pbgi.bounces")
    parser.add_argument("--output-dir", type=Path, metavar="DIR",
                        help="where the PNG (and --save's copy) go; default: next to the file")
    parser.add_argument("--save", action="store_true",
                        help="write <stem>_compare.blend with the three attributes")
    return parser


def corner_positions(obj) -> np.ndarray:
    mesh = obj.data
    cv = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", cv)
    co = np.empty(len(mesh.vertices) * 3, np.float64)
    mesh.vertices.foreach_get("co", co)
    m = np.array(obj.matrix_world, np.float64)
    return (co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3])[cv]


def _write_colors(obj, name: str, rgb: np.ndarray) -> None:
    colors = obj.data.color_attributes
    old = colors.get(name)
    if old is not None:
        colors.remove(old)
    attr = colors.new(name, "FLOAT_COLOR", "CORNER")
    rgba = np.ones((rgb.shape[0], 4), np.float32)
    rgba[:, :3] = rgb
    attr.data.foreach_set("color", rgba.ravel())


class _Saved:
    """Scene state the Cycles bake changes, restored on exit."""

    def __init__(self, scene, objects):
        self.scene = scene
        self.objects = objects
        self.engine = scene.render.engine
        c = scene.cycles
        self.cycles = {k: getattr(c, k) for k in (
            "samples", "use_denoising", "use_adaptive_sampling", "max_bounces",
            "diffuse_bounces", "glossy_bounces", "transmission_bounces", "volume_bounces",
            "transparent_max_bounces", "sample_clamp_direct", "sample_clamp_indirect")}
        bake = scene.render.bake
        self.bake = {k: getattr(bake, k) for k in ("target", "use_selected_to_active",
                                                    "use_clear")}
        self.active_color = {o.name: o.data.color_attributes.active_color_name for o in objects}
        self.selected = [o for o in bpy.context.view_layer.objects if o.select_get()]
        self.active = bpy.context.view_layer.objects.active

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        scene = self.scene
        scene.render.engine = self.engine
        for k, v in self.cycles.items():
            setattr(scene.cycles, k, v)
        for k, v in self.bake.items():
            setattr(scene.render.bake, k, v)
        for obj in self.objects:
            if self.active_color[obj.name]:
                obj.data.color_attributes.active_color_name = self.active_color[obj.name]
        for obj in bpy.context.view_layer.objects:
            obj.select_set(obj in self.selected)
        bpy.context.view_layer.objects.active = self.active
        return False


def cycles_bake(scene, objects, pass_filter: set[str], samples: int, bounces: int) -> float:
    """Cycles' Diffuse bake of `objects` into CYCLES_ATTRIBUTE (CORNER float colors); returns
    the seconds of the bake operator. The caller restores the scene (`_Saved`)."""
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.samples = samples
    c.use_denoising = False
    c.use_adaptive_sampling = False
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    c.max_bounces = max(bounces, 1)
    c.diffuse_bounces = bounces
    c.glossy_bounces = c.transmission_bounces = c.volume_bounces = 0
    c.transparent_max_bounces = 0
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    for obj in objects:
        colors = obj.data.color_attributes
        old = colors.get(CYCLES_ATTRIBUTE)
        if old is not None:
            colors.remove(old)
        colors.active_color = colors.new(CYCLES_ATTRIBUTE, "FLOAT_COLOR", "CORNER")
        obj.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]
    start = time.perf_counter()
    result = bpy.ops.object.bake(type="DIFFUSE", pass_filter=pass_filter,
                                 target="VERTEX_COLORS", use_selected_to_active=False,
                                 use_clear=True)
    if result != {"FINISHED"}:
        raise PbgiError(f"Cycles' bake did not finish ({result})")
    return time.perf_counter() - start


def compare_scene(scene, samples: int, override: dict | None = None
                  ) -> tuple[Comparison, float, float, list[str]]:
    """Bake `scene` with pbgi and with Cycles, compare, write ERROR_ATTRIBUTE; returns
    (comparison, pbgi seconds, Cycles seconds, the baked object names)."""
    from .bake_scene import bake_scene

    values = {"target": "VERTEX_COLORS", "attribute_name": PBGI_ATTRIBUTE,
              "attribute_domain": "CORNER", **(override or {})}
    start = time.perf_counter()
    report = bake_scene(scene, bpy.context.evaluated_depsgraph_get(), values)
    pbgi_seconds = time.perf_counter() - start
    objects = [scene.objects[name] for name in report.baked]
    if not objects:
        raise PbgiError("Nothing was baked, so there is nothing to compare")
    pbgi = scene.pbgi
    passes = {name for name, on in (("DIRECT", pbgi.use_pass_direct),
                                    ("INDIRECT", pbgi.use_pass_indirect),
                                    ("COLOR", pbgi.use_pass_color)) if on}
    bounces = int(values.get("bounces", pbgi.bounces))
    with _Saved(scene, objects):
        cycles_seconds = cycles_bake(scene, objects, passes, samples, bounces)
    ours = {o.name: read_colors(o.data.color_attributes[PBGI_ATTRIBUTE]) for o in objects}
    theirs = {o.name: read_colors(o.data.color_attributes[CYCLES_ATTRIBUTE]) for o in objects}
    result = compare(ours, theirs, {o.name: corner_positions(o) for o in objects})
    for obj in objects:
        _write_colors(obj, ERROR_ATTRIBUTE, error_colors(ours[obj.name], theirs[obj.name]))
    return result, pbgi_seconds, cycles_seconds, [o.name for o in objects]


def main(argv: list[str], prog: str) -> int:
    """`compare` subcommand; returns the exit status."""
    from .preview_render import render_preview

    parser = build_parser(prog)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.samples < 1:
        print("pbgi compare: --samples must be at least 1", file=sys.stderr)
        return 2
    if not args.file.is_file():
        print(f"pbgi compare: {args.file}: file not found", file=sys.stderr)
        return 1
    bpy.ops.wm.open_mainfile(filepath=str(args.file.resolve()), load_ui=False)
    scene = bpy.context.scene
    override = {} if args.bounces is None else {"bounces": args.bounces}
    try:
        result, pbgi_s, cycles_s, names = compare_scene(scene, args.samples, override)
    except PbgiError as exc:
        print(f"pbgi compare: {exc}", file=sys.stderr)
        return 1
    print(f"\npbgi {pbgi_s:.2f} s, Cycles {args.samples} samples {cycles_s:.2f} s "
          f"(relative RMSE includes Cycles' own noise)")
    print(result.table())
    folder = args.output_dir or args.file.parent
    folder.mkdir(parents=True, exist_ok=True)
    png = folder / f"{args.file.stem}_compare_error.png"
    for name in names:
        scene.objects[name].data.color_attributes.active_color_name = ERROR_ATTRIBUTE
    render_preview(scene, names, ERROR_ATTRIBUTE, png, auto_exposure=False)
    print(f"pbgi compare: error picture {png} (blue: pbgi darker, red: brighter, "
          f"full color at 25%)")
    if args.save:
        out = folder / f"{args.file.stem}_compare.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(out.resolve()), copy=True, check_existing=False)
        print(f"pbgi compare: saved {out}")
    return 0
