"""Bake the accuracy suite's scenes with pbgi and compare them with their Cycles references.

    .venv/bin/python tests/blender/suite_eval.py                      # every suite reference
    .venv/bin/python tests/blender/suite_eval.py hard_indirect_b1 --set max_solid_angle=0.01

Prints, per reference, the per-object table of `addon.core.compare` (mean ratio, relative
RMSE, worst corners) with the reference's noise floor, and a summary line per reference. The
tests in `test_suite_vs_cycles.py` use the same functions.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import bpy  # noqa: I001
import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
for path in (HERE, HERE.parent / "reference", ROOT):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import addon  # noqa: E402
import refdata  # noqa: E402
import suite  # noqa: E402
from addon.blender import properties  # noqa: E402
from addon.blender.compare import corner_positions  # noqa: E402
from addon.core.compare import Comparison, compare  # noqa: E402
from addon.core.receivers import point_domain_mean  # noqa: E402
from readback import attribute_rgba  # noqa: E402

PASS_SETTINGS = {"DIRECT": "use_pass_direct", "INDIRECT": "use_pass_indirect",
                 "COLOR": "use_pass_color"}


def ensure_registered() -> None:
    from addon import blender

    if not blender.is_registered():
        addon.register()


def pbgi_bake(objects, **settings) -> tuple[dict[str, np.ndarray], float]:
    """Reset scene.pbgi to its defaults, apply `settings`, bake; returns ({object: float64
    (n_corners, 3)}, seconds of the operator)."""
    ensure_registered()
    scene = bpy.context.scene
    for name in properties.SETTING_NAMES:
        scene.pbgi.property_unset(name)
    for key, value in settings.items():
        setattr(scene.pbgi, key, value)
    start = time.perf_counter()
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    seconds = time.perf_counter() - start
    out = {}
    for obj in objects:
        attr = obj.data.color_attributes[scene.pbgi.attribute_name]
        assert (attr.domain, attr.data_type) == ("CORNER", "FLOAT_COLOR")
        out[obj.name] = attribute_rgba(attr)[:, :3].astype(np.float64)
    return out, seconds


AO_REFERENCES = ("interior_ao", "cornell_ao")
"""Vertex AO references (Cycles' AO bake, tests/reference/render_cycles.py)."""


def reference_settings(ref: refdata.Reference) -> dict:
    """The pbgi settings that bake what the reference holds (passes, bounces; or AO)."""
    if ref.meta.get("bake_type") == "AO":
        return {"bake_type": "AO"}
    passes = set(ref.meta["pass_filter"])
    settings = {prop: key in passes for key, prop in PASS_SETTINGS.items()}
    settings["bounces"] = int(ref.meta["bounces"])
    return settings


def point_domain(values: dict[str, np.ndarray], ref: refdata.Reference) -> dict:
    """Per corner, the mean over the corners of its vertex (Cycles' POINT domain), for each
    object; vertices are found as equal corner positions of the reference."""
    out = {}
    for name, v in values.items():
        _, vertex = np.unique(np.round(ref.positions(name), 6), axis=0, return_inverse=True)
        vertex = vertex.reshape(-1)
        out[name] = point_domain_mean(v, vertex, int(vertex.max()) + 1)[vertex]
    return out


def evaluate(name: str, **overrides) -> tuple[Comparison, Comparison, float, float]:
    """Build the reference's scene, bake it with pbgi (the reference's passes and bounces,
    default settings unless overridden); returns (corner comparison, POINT-domain comparison,
    the reference's noise floor, seconds)."""
    ref = refdata.load(name)
    objects = build(ref)
    check_corners(objects, ref)
    values, seconds = pbgi_bake(objects, **{**reference_settings(ref), **overrides})
    reference = {o: ref.mean(o) for o in ref.objects}
    positions = {o: ref.positions(o) for o in ref.objects}
    corner = compare(values, reference, positions)
    point = compare(point_domain({o: values[o] for o in ref.objects}, ref),
                    point_domain(reference, ref), positions)
    return corner, point, refdata.noise_floor(ref), seconds


EDGE_TOLERANCE = 1e-3
"""A corner whose shading normal is this far (1 - cos) from its face's lies on a smooth edge."""


def edge_vertex_ratio(name: str, object_name: str) -> tuple[float, int]:
    """Bake reference `name` (default settings) and compare, over the vertices of
    `object_name` on its smooth-shaded edges (a corner's shading normal apart from its face's)
    that the reference lights (POINT domain, above 2% of the object's mean), mean pbgi / mean
    Cycles; returns (that ratio, the vertices compared)."""
    ref = refdata.load(name)
    objects = build(ref)
    values, _ = pbgi_bake(objects, **reference_settings(ref))
    mesh = bpy.data.objects[object_name].data
    loop_face = np.zeros(len(mesh.loops), np.int64)
    for poly in mesh.polygons:
        loop_face[poly.loop_start:poly.loop_start + poly.loop_total] = poly.index
    face_normal = np.array([p.normal[:] for p in mesh.polygons])[loop_face]
    corner_normal = np.array([n.vector[:] for n in mesh.corner_normals])
    edge = 1.0 - np.einsum("ij,ij->i", face_normal, corner_normal) > EDGE_TOLERANCE
    vertex = np.array([loop.vertex_index for loop in mesh.loops])
    count = len(mesh.vertices)
    x = point_domain_mean(values[object_name], vertex, count).astype(np.float64)
    r = point_domain_mean(ref.mean(object_name), vertex, count).astype(np.float64)
    rows = np.unique(vertex[edge])
    rows = rows[r[rows].mean(axis=1) > 0.02 * ref.mean(object_name).mean()]
    return float(x[rows].mean() / r[rows].mean()), int(rows.size)


def build(ref: refdata.Reference) -> list:
    """Build the reference's scene (a suite builder, or one of scenes.py's); for an AO
    reference, with its world AO distance."""
    import scenes

    builder = ref.meta["builder"]
    objects = (suite.BUILDERS[builder] if builder in suite.BUILDERS
               else getattr(scenes, builder))()
    if ref.meta.get("bake_type") == "AO":
        scene = bpy.context.scene
        if scene.world is None:
            scene.world = bpy.data.worlds.new("World")
        scene.world.light_settings.distance = float(ref.meta["ao_distance"])
    return objects


def check_corners(objects, ref: refdata.Reference) -> None:
    """The rebuilt scene has the reference's corners, in its order (AssertionError naming the
    object otherwise: a builder changed, or is not deterministic)."""
    bpy.context.view_layer.update()
    by_name = {o.name: o for o in objects}
    for name in ref.objects:
        here = corner_positions(by_name[name])
        there = ref.positions(name)
        assert here.shape == there.shape and np.allclose(here, there, atol=1e-4), (
            f"{ref.name}: the corners of {name} differ from the reference's; re-render it "
            f"(tests/reference/render_cycles.py {ref.name} --force)")


def _value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", help="suite references (default: all on disk)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a scene.pbgi setting for every bake")
    parser.add_argument("--quiet", action="store_true", help="summary lines only")
    args = parser.parse_args(argv)
    overrides = dict((k, _value(v)) for k, v in (s.split("=", 1) for s in args.set))
    names = args.names or [n for n in (*suite.SUITE, *AO_REFERENCES)
                           if n in refdata.available()]
    summary = []
    for name in names:
        corner, point, floor, seconds = evaluate(name, **overrides)
        if not args.quiet:
            print(f"\n== {name} (noise floor {floor:.2%}, pbgi {seconds:.1f} s)")
            print(corner.table())
        summary.append(f"{name:24s} corner {corner.rel_rmse:7.2%}  point {point.rel_rmse:7.2%}"
                       f"  ratio {corner.ratio:6.3f}  floor {floor:6.2%}  {seconds:6.1f} s")
    print("\n" + "\n".join(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
