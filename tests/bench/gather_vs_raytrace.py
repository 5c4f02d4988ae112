"""The gather against brute-force ray tracing, at a few points, with the same surfel radiance.

    .venv/bin/python tests/bench/gather_vs_raytrace.py tests/bench/data/interior.scene.npz \
        --origin=-0.06,2.651515,1.306667 --point=-3.5,3.727,0.6,1,0,0 --point=2,1.5,0.01,0,0,1 \
        [--rays 20000] [--pixels 6] [--json out/gather_vs_raytrace.json]

(the origin is that of the committed interior.scene.npz, the suite's interior: the points are
the Shelf's face toward the lit room and the lit room's floor).

What a suite comparison cannot tell apart: is pbgi off because the surfels' light is wrong, or
because the gather (clusters, raster cube, compositing) sees it wrongly? This takes the bake's
first-bounce surfel radiance (albedo x direct light of lamps and world, with the closed-shell
openness, plus emission), gathers it at each point with the kernel and with its numpy twin,
and estimates the same integral by tracing cosine-distributed rays against the triangles
(brute force, `raytraced_gather.raytraced_gather`): a ray that meets a triangle's front takes the
radiance of the nearest surfel of that triangle, a back face gives 0 (an emitter's backward
twin: its emission). The ratio gather / ray traced is the gather's own error there.

`--pixels K` also prints, per point, the K raster-cube pixels where the twin's cube differs
most from the ray-traced estimate binned into the same pixels (`raster_cube.pixel_of`), with
the pixel's layers: where light leaks through a wall, or a lit surface is diluted.

Points are in the exported scene's frame; `--origin` (what `export_scene.py` prints) is
subtracted from them first, so Blender's world coordinates can be given (write `--point=-1,...`:
argparse reads a leading minus as an option).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from addon.core.bake import direct_at_surfels  # noqa: E402
from addon.core.bvh import TriangleBVH  # noqa: E402
from addon.core.cl_runtime import get_runtime  # noqa: E402
from addon.core.cluster_tree import build_cluster_tree  # noqa: E402
from addon.core.enclosure import StraddlingSurfels  # noqa: E402
from addon.core.gather import Gatherer  # noqa: E402
from addon.core.gather_reference import render_cube  # noqa: E402
from addon.core.raster_cube import pixel_directions, pixel_of, pixel_weights  # noqa: E402
from addon.core.raytraced_gather import raytraced_gather  # noqa: E402
from addon.core.scene import SceneArrays  # noqa: E402
from addon.core.settings import BakeSettings  # noqa: E402
from addon.core.surfels import make_surfels, target_surfel_radius, with_back_emission  # noqa: E402


def first_bounce_radiance(rt, scene: SceneArrays, surfels, settings: BakeSettings):
    """The bake's first-bounce surfel radiance (bake.py steps 2-3 before any gather of it):
    albedo x direct light (closed-shell openness applied), plus emission. float32 (S, 3)."""
    bvh = TriangleBVH.build(scene)
    straddling = StraddlingSurfels.find(rt, scene, surfels, bvh)
    direct = direct_at_surfels(rt, scene, surfels, straddling, settings, bvh)
    return ((surfels.albedo * direct + surfels.emission) * straddling.open[:, None]
            ).astype(np.float32)


def pixel_report(tree, radiance: np.ndarray, point, normal, settings: BakeSettings, offset,
                 rays: np.ndarray, k: int) -> list[str]:
    """The k pixels where the twin's cube and the binned rays differ most, with their layers."""
    power = tree.node_power(radiance).astype(np.float64)
    rc, frame = render_cube(tree, power, np.asarray(radiance, np.float64)[tree.surfel_order],
                            point, normal, res=settings.raster_resolution,
                            max_solid_angle=settings.max_solid_angle, offset=offset)
    cube = rc.pixel_values(pixel_weights(rc.res)).mean(axis=1) / np.pi
    pixel = pixel_of(rc.res, rays[:, :3] @ frame.T)
    traced = np.bincount(pixel[pixel >= 0], weights=rays[pixel >= 0, 3:].mean(axis=1),
                         minlength=rc.npix) / len(rays)
    world = pixel_directions(rc.res) @ frame
    lines = [f"    twin {cube.sum():.4f}, ray traced {traced.sum():.4f}; worst pixels:"]
    for p in np.argsort(-np.abs(cube - traced))[:k]:
        lines.append(
            f"    pixel {p:3d} toward {np.round(world[p], 2)}: cube {cube[p]:.4f} traced "
            f"{traced[p]:.4f} | front cov {rc.front_cov[p]:.2f} depth [{rc.front_z[p]:.2f}, "
            f"{rc.front_zmax[p]:.2f}] | back cov {rc.back_cov[p]:.2f} nearest {rc.back_z[p]:.2f}")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scene", help="an exported scene (.npz, export_scene.py)")
    parser.add_argument("--point", action="append", required=True, metavar="X,Y,Z,NX,NY,NZ")
    parser.add_argument("--origin", default="0,0,0", help="subtracted from the points")
    parser.add_argument("--rays", type=int, default=20000)
    parser.add_argument("--pixels", type=int, default=0, metavar="K")
    parser.add_argument("--device", default=None, help="OpenCL device name (default: auto)")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)

    scene = SceneArrays.load_npz(args.scene)
    origin = np.array([float(c) for c in args.origin.split(",")])
    spec = np.array([[float(c) for c in p.split(",")] for p in args.point])
    if spec.shape[1] != 6:
        parser.error("--point takes six numbers: position and normal")
    points = spec[:, :3] - origin
    normals = spec[:, 3:] / np.linalg.norm(spec[:, 3:], axis=1, keepdims=True)

    settings = BakeSettings(use_direct=False, use_color=False)
    rt = get_runtime(args.device)
    surfels = with_back_emission(make_surfels(scene, settings))
    tree = build_cluster_tree(surfels)
    offset = 0.01 * target_surfel_radius(scene, settings)
    gatherer = Gatherer(rt, tree, res=settings.raster_resolution,
                        max_solid_angle=settings.max_solid_angle, offset=offset)
    radiance = first_bounce_radiance(rt, scene, surfels, settings)
    gathered = gatherer.gather(points.astype(np.float32), normals.astype(np.float32),
                               radiance).mean(axis=1)
    print(f"{scene.triangle_count} triangles, {surfels.count} surfels, device {rt.info.label}")
    print(f"{'point':>34s} {'normal':>20s} {'gather':>9s} {'traced':>9s} {'ratio':>6s}")
    rows = []
    for i, (p, n) in enumerate(zip(points, normals)):
        value, rays = raytraced_gather(scene, surfels, radiance, p, n, args.rays, seed=i)
        traced = float(value.mean())
        ratio = float(gathered[i]) / traced if traced > 0 else float("nan")
        rows.append({"point": spec[i, :3].tolist(), "normal": n.tolist(),
                     "gather": float(gathered[i]), "traced": traced, "ratio": ratio})
        print(f"{np.array2string(spec[i, :3], precision=3):>34s} "
              f"{np.array2string(n, precision=2):>20s} {gathered[i]:9.4f} {traced:9.4f} "
              f"{ratio:6.3f}")
        if args.pixels:
            print("\n".join(pixel_report(tree, radiance, p, n, settings, offset, rays,
                                         args.pixels)))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"scene": args.scene, "rays": args.rays,
                                               "points": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
