"""Headless batch bake: `python -m addon.cli SCENE.blend ...` or `blender -b -c pbgi_bake ...`
(`addon/cli.py` is the `python -m` entry point; this is the command itself).

Each file is opened, baked with its own `scene.pbgi` settings (the options here override them
for this run only), and optionally saved as a copy and previewed. A failing file is reported
and the next one still bakes; the exit code is 0 only when every file baked.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

EPILOG = """\
outputs:
  images     the Image Textures target saves <object>_<attribute>.exr into
             <output-dir>/pbgi/<stem>/, or into pbgi/<stem>/ next to the input without
             --output-dir
  --save     writes <output-dir>/<stem>_baked.blend, or <stem>_baked.blend next to the input
             when no --output-dir is given; the input file itself is never overwritten. A file
             whose bake failed is never saved.
  --preview  renders <output-dir>/<stem>_preview.png (next to the input without --output-dir):
             Workbench, flat lighting, showing the baked color attribute through the scene's
             camera (or a camera framing the scene), auto-exposed. It renders a copy of the
             scene; the user's scene, materials and saved files are not changed.

compare:
  %(prog)s compare SCENE.blend [--samples N] [--bounces N] [--output-dir DIR] [--save]
             bakes the scene with pbgi and with Cycles' Diffuse bake (same passes and bounces),
             prints a per-object error table (mean ratio, relative RMSE, worst corners) and
             writes the PBGI_Compare_Error false-color attribute and <stem>_compare_error.png

exit status: 0 when every file baked, 1 when any failed, 2 for bad arguments (or two inputs
that would write one output), 130 when interrupted (Ctrl+C, SIGTERM): the summary so far is
printed, files already saved stay, and a file being baked is not saved (.blend and .exr files
are written under temporary names and renamed into place).
"""


@dataclass
class FileResult:
    """How one file went, for the summary table."""

    path: str
    ok: bool
    message: str
    objects: int = 0
    seconds: float = 0.0
    outputs: tuple[str, ...] = ()


PASSES = ("direct", "indirect", "color")


def _int_in(text: str, lo: int, hi: int) -> int:
    """`text` as an integer in lo..hi, or an argparse error that says what is expected."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer {lo}..{hi}, got {text!r}") \
            from None
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"expected {lo}..{hi}, got {value}")
    return value


def _bounces(text: str) -> int:
    return _int_in(text, 1, 8)


def _image_size(text: str) -> int:
    return _int_in(text, 8, 16384)


def _passes(text: str) -> tuple[str, ...]:
    names = tuple(p.strip().lower() for p in text.split(",") if p.strip())
    unknown = [p for p in names if p not in PASSES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"expected a comma-separated subset of {','.join(PASSES)}, got {text!r}")
    return names


def build_parser(prog: str = "python -m addon.cli") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog, description="Bake light (or ambient occlusion) with pbgi into each .blend "
                               "file's meshes or images.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="+", metavar="SCENE.blend", help=".blend files to bake")
    parser.add_argument("--target", choices=["VERTEX_COLORS", "IMAGE_TEXTURES"],
                        help="override the scene's pbgi target")
    parser.add_argument("--bake-type", choices=["DIFFUSE", "AO"], type=str.upper,
                        help="override the scene's pbgi bake type: DIFFUSE (light, the passes "
                             "below) or AO (ambient occlusion within the world's AO distance)")
    parser.add_argument("--passes", type=_passes, metavar="LIST",
                        help="override the Diffuse passes: a comma-separated subset of "
                             "direct,indirect,color (Cycles' default is all three)")
    parser.add_argument("--bounces", type=_bounces, metavar="N",
                        help="override the number of indirect bounces (1..8)")
    parser.add_argument("--image-size", type=_image_size, metavar="PX",
                        help="override the width = height of baked images (8..16384)")
    parser.add_argument("--output-dir", metavar="DIR", type=Path,
                        help="folder for --save and --preview outputs (created if missing)")
    parser.add_argument("--save", action="store_true",
                        help="save each baked file as <stem>_baked.blend (see below)")
    parser.add_argument("--preview", action="store_true",
                        help="render <stem>_preview.png of the baked result (see below)")
    return parser


def _ensure_registered() -> None:
    from .. import blender

    if not blender.is_registered():
        blender.register()


def _output_path(source: Path, output_dir: Path | None, suffix: str) -> Path:
    folder = output_dir if output_dir is not None else source.parent
    return folder / f"{source.stem}{suffix}"


def bake_file(path: Path, args: argparse.Namespace) -> FileResult:
    """Open, bake, and (if asked) save and preview one file. Never raises."""
    import bpy

    from ..core.errors import PbgiError
    from .bake_scene import bake_scene
    from .preview_render import render_preview
    from .progress import console_progress

    start = time.perf_counter()
    if not path.is_file():
        return FileResult(str(path), False, "file not found")
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path.resolve()), load_ui=False)
    except Exception as exc:
        return FileResult(str(path), False, f"could not open: {str(exc).strip()}")
    override = {}
    if args.target is not None:
        override["target"] = args.target
    if args.bake_type is not None:
        override["bake_type"] = args.bake_type
    if args.passes is not None:
        for name in PASSES:
            override[f"use_pass_{name}"] = name in args.passes
    if args.bounces is not None:
        override["bounces"] = args.bounces
    if args.image_size is not None:
        override["image_size"] = args.image_size
    scene = bpy.context.scene
    try:
        depsgraph = bpy.context.evaluated_depsgraph_get()
        from .writeback import blend_folder_name

        # The image target: beside the outputs, not the input, one folder per input file.
        images = (str(args.output_dir.resolve() / "pbgi" / blend_folder_name(str(path)))
                  if args.output_dir is not None else None)
        report = bake_scene(scene, depsgraph, override, progress=console_progress(),
                            image_folder=images)
    except PbgiError as exc:
        return FileResult(str(path), False, str(exc), seconds=time.perf_counter() - start)
    except Exception as exc:
        traceback.print_exc()
        return FileResult(str(path), False, f"unexpected error {type(exc).__name__}: {exc}",
                          seconds=time.perf_counter() - start)
    for msg in report.messages:
        print(f"pbgi: warning: {msg}")
    print(report.summary())
    outputs = []
    try:
        if args.output_dir is not None:
            args.output_dir.mkdir(parents=True, exist_ok=True)
        if args.save:
            out = _output_path(path, args.output_dir, "_baked.blend")
            bpy.ops.wm.save_as_mainfile(filepath=str(out.resolve()), copy=True,
                                        check_existing=False)
            outputs.append(str(out))
            print(f"pbgi: saved {out}")
        if args.preview and report.images:
            print("pbgi: --preview shows color attributes; the baked images are "
                  + ", ".join(report.images))
        elif args.preview:
            out = _output_path(path, args.output_dir, "_preview.png")
            render_preview(scene, report.baked, str(scene.pbgi.attribute_name), out)
            outputs.append(str(out))
            print(f"pbgi: preview {out}")
    except Exception as exc:
        return FileResult(str(path), False, f"baked, but writing outputs failed: {exc}",
                          objects=len(report.baked), seconds=time.perf_counter() - start,
                          outputs=tuple(outputs))
    return FileResult(str(path), True, f"baked {len(report.baked)} object(s)",
                      objects=len(report.baked), seconds=time.perf_counter() - start,
                      outputs=tuple(outputs))


def print_summary(results: list[FileResult], stream=None) -> None:
    stream = stream or sys.stdout
    print("\npbgi summary", file=stream)
    width = max([len(r.path) for r in results] + [4])
    print(f"  {'file':<{width}}  status  objects  seconds  message", file=stream)
    for r in results:
        status = "ok" if r.ok else "FAILED"
        print(f"  {r.path:<{width}}  {status:<6}  {r.objects:7d}  {r.seconds:7.2f}  {r.message}",
              file=stream)
    failed = sum(not r.ok for r in results)
    print(f"  {len(results) - failed} baked, {failed} failed", file=stream, flush=True)


def _output_clash(paths: list[Path], args: argparse.Namespace) -> str | None:
    """Why two inputs would write the same output file (checked before any bake), or None."""
    suffixes = (["_baked.blend"] if args.save else []) + (["_preview.png"] if args.preview
                                                          else [])
    seen: dict[Path, Path] = {}
    for path in paths:
        for suffix in suffixes:
            out = _output_path(path, args.output_dir, suffix).resolve()
            first = seen.setdefault(out, path)
            if first is not path:
                return (f"'{first}' and '{path}' would both write '{out}'; bake them in "
                        f"separate runs with different --output-dir folders, or rename one")
    return None


def main(argv: list[str] | None = None, prog: str = "python -m addon.cli") -> int:
    """Entry point of both command lines; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["compare"]:  # pbgi against Cycles on one scene (compare.py)
        _ensure_registered()
        from . import compare

        return compare.main(argv[1:], prog)
    parser = build_parser(prog)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or bad arguments (2): Blender's -c wants a number
        return int(exc.code or 0)
    clash = _output_clash([Path(f) for f in args.files], args)
    if clash:
        print(f"pbgi: error: {clash}", file=sys.stderr, flush=True)
        return 2
    _ensure_registered()
    results: list[FileResult] = []
    previous = _stop_on_sigterm()
    try:
        for name in args.files:
            path = Path(name)
            print(f"pbgi: {path}", flush=True)
            result = bake_file(path, args)
            if not result.ok:
                print(f"pbgi: error: {path}: {result.message}", file=sys.stderr, flush=True)
            results.append(result)
    except KeyboardInterrupt:  # Ctrl+C or SIGTERM: the summary so far, no traceback
        done = {r.path for r in results}
        results += [FileResult(str(n), False, "not baked: interrupted") for n in args.files
                    if str(Path(n)) not in done]
        print("\npbgi: interrupted; files not finished were not saved", file=sys.stderr,
              flush=True)
        print_summary(results)
        return 130
    finally:
        _restore_sigterm(previous)
    print_summary(results)
    return 0 if all(r.ok for r in results) else 1


def _stop_on_sigterm():
    """SIGTERM (a batch system's stop) ends the batch like Ctrl+C: KeyboardInterrupt."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def stop(_signum, _frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, stop)


def _restore_sigterm(previous) -> None:
    import signal

    if previous is not None:
        signal.signal(signal.SIGTERM, previous)


def _exit(status: int) -> None:
    """End `python -m addon.cli`. The bpy module before 5.0 segfaults in its C++ static
    destructors once Python is finalized (bpy_class_free -> PyGILState_Ensure) whenever Python
    callbacks are registered, as the add-on's are: run the exit handlers, then leave at once."""
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.version < (5, 0, 0):
        import atexit
        import os

        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)



def run_and_exit() -> None:
    """`python -m addon.cli`: run `main` on sys.argv and end the process with its status."""
    _exit(main())
