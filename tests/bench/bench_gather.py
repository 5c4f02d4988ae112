"""Gather benchmark: every traversal variant on exported scene arrays (no bpy).

    python tests/bench/bench_gather.py [--scene tests/bench/data/cornell_box.npz]
        [--sizes 50000,500000,2000000] [--device NVIDIA] [--json out/bench_gather.json]
        [--quick] [--only stack/kdtree,chunked_local/kdtree/c64] [--half] [--parts 6]

For each scene size (surfel budget; the receivers are the surfels themselves, as in a bounce)
it builds surfels, the tree and one bounce of real radiance (albedo x direct light), then times
one gather per variant (kernel time from first launch to last read-back; the receiver sort and
the node power sums are timed apart): the stack traversal unordered, kd-tree reordered and
Morton reordered, the chunked __local traversal (several chunk sizes, both chunk orders) and
the paper's __constant chunks (one launch per needed chunk, receiver state in global memory),
unordered and reordered, at several work-group sizes (with --quick, sizes over 1M surfels
(--reduced-above) run only the baseline and the best of each family). It prints, per variant,
seconds per bounce, receivers per second, the speedup over the unordered stack baseline of the
same size and card, the counters (mean nodes visited, far/mid/near splats, chunks loaded per
work-group, work-group divergence = union of visited nodes over mean visited; for __constant
chunks the launches and the chunks a receiver drew in), the reordering
time, the peak host memory, a log-log fit of time per receiver against surfel count, and the
best variant's time per bounce scaled to 1M receivers. All ratios
come from one run on one device.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from addon.core.cluster_tree import build_cluster_tree  # noqa: E402
from addon.core.direct import direct_light  # noqa: E402
from addon.core.errors import DeviceError  # noqa: E402
from addon.core.gather import Gatherer  # noqa: E402
from addon.core.records import COUNTER_NAMES, group_union  # noqa: E402
from addon.core.scene import SceneArrays  # noqa: E402
from addon.core.settings import BakeSettings  # noqa: E402
from addon.core.surfels import make_surfels, target_surfel_radius  # noqa: E402


def variants(quick: bool, is_gpu: bool, big: bool = False) -> list[dict]:
    """The variants for one size; `big` (--quick, over --reduced-above surfels): the baseline and
    the best of each family only, so that the 2M size fits one 10-minute run on the GPU."""
    if quick and big:
        ls = 64 if is_gpu else 8
        out = [dict(traversal="stack", reorder="none", local_size=ls),
               dict(traversal="stack", reorder="morton", local_size=ls),
               dict(traversal="chunked_local", reorder="none", local_size=ls, chunk_size=64,
                    chunk_order="depth_first", pending_size=384),
               dict(traversal="chunked_local", reorder="morton", local_size=2 * ls,
                    chunk_size=64, chunk_order="depth_first", pending_size=384)]
        for chunk_size in (64, 128):
            out.append(dict(traversal="chunked_constant", reorder="morton", local_size=ls,
                            chunk_size=chunk_size, pending_size=1024))
        return out
    if is_gpu:
        local = [64, 128] if quick else [32, 64, 128]
    else:
        local = [8]
    out = []
    for ls in local:
        for reorder in ("none", "kdtree", "morton"):
            out.append(dict(traversal="stack", reorder=reorder, local_size=ls))
        for chunk_size in ([64, 128] if quick else [64, 128, 256]):
            for reorder in ("none", "kdtree", "morton"):
                for order in ("depth_first",) if quick else ("depth_first", "sweep"):
                    out.append(dict(traversal="chunked_local", reorder=reorder, local_size=ls,
                                    chunk_size=chunk_size, chunk_order=order,
                                    pending_size=384))
        # The paper's __constant chunks (one launch per chunk; 256 nodes fill 60 of the 64 KiB).
        for chunk_size in ([64, 128] if quick else [64, 128, 256]):
            for reorder in ("none", "morton") if quick else ("none", "kdtree", "morton"):
                out.append(dict(traversal="chunked_constant", reorder=reorder, local_size=ls,
                                chunk_size=chunk_size, pending_size=1024))
    return out


def label(v: dict) -> str:
    half = "/half" if v.get("cube_half") else ""
    if v["traversal"] == "stack":
        parts = f"/p{v['cube_parts']}" if v.get("cube_parts", 1) > 1 else ""
        return f"stack/{v['reorder']}/wg{v['local_size']}{parts}{half}"
    if v["traversal"] == "chunked_constant":
        return f"chunked_constant/{v['reorder']}/c{v['chunk_size']}/wg{v['local_size']}{half}"
    return (f"chunked_local/{v['reorder']}/c{v['chunk_size']}/{v['chunk_order']}"
            f"/wg{v['local_size']}{half}")


def selected(all_variants: list[dict], only: str, half: bool,
             cube_parts: list[int] = ()) -> list[dict]:
    """The variants whose label contains one of the comma-separated `only` parts (all when
    empty), each followed by its half-float-cube twin with `half` (raster.h CUBE_HALF) and,
    for the stack, its twins with the cube in each of `cube_parts` parts (raster.h CUBE_PARTS).
    The unordered stack baseline always runs first: speedups are relative to it."""
    parts = [p for p in only.split(",") if p]
    base = [v for v in all_variants if v["traversal"] == "stack" and v["reorder"] == "none"][:1]
    out = base + [v for v in all_variants if v not in base
                  and (not parts or any(p in label(v) for p in parts))]
    if half:
        out = [w for v in out for w in (v, {**v, "cube_half": True})]
    for_parts = [{**v, "cube_parts": 1} if v["traversal"] == "stack" else v for v in out]
    return [w for v in for_parts for w in [v] + [{**v, "cube_parts": p} for p in cube_parts
                                                  if v["traversal"] == "stack" and p > 1]]


def run(args) -> dict:
    from addon.core.cl_runtime import get_runtime

    rt = get_runtime(args.device)
    print(f"device: {rt.info.label} ({rt.info.compute_units} compute units)", flush=True)
    scene = SceneArrays.load_npz(args.scene)
    rows = []
    for size in [int(s) for s in args.sizes.split(",")]:
        settings = BakeSettings(surfel_budget=size)
        t0 = time.perf_counter()
        surfels = make_surfels(scene, settings)
        tree = build_cluster_tree(surfels)
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        direct = direct_light(rt, scene, surfels.position, surfels.normal, settings)
        t_direct = time.perf_counter() - t0
        radiance = (surfels.albedo * direct).astype(np.float32)
        receivers = surfels.count if not args.receivers else min(args.receivers, surfels.count)
        pick = np.random.default_rng(0).permutation(surfels.count)[:receivers] \
            if receivers < surfels.count else np.arange(surfels.count)
        pos, nrm = surfels.position[pick], surfels.normal[pick]
        offset = 0.01 * target_surfel_radius(scene, settings)
        print(f"\nsurfels {surfels.count}, nodes {tree.node_count}, receivers {receivers}; "
              f"surfels+tree {t_build:.2f}s, direct {t_direct:.2f}s", flush=True)
        base_time = None
        reference = None
        t_size = time.perf_counter()
        big = surfels.count > args.reduced_above
        for v in selected(variants(args.quick, rt.info.is_gpu, big=big), args.only, args.half,
                          [int(p) for p in args.parts.split(",") if p]):
            try:
                g = Gatherer(rt, tree, offset=offset, counters=False, fallback_to_stack=False, **v)
                g.gather(pos[:4096], nrm[:4096], radiance)  # build + warm up
                t0 = time.perf_counter()
                value = g.gather(pos, nrm, radiance)
            except DeviceError as exc:  # e.g. a pending list too short for this scene
                print(f"  {label(v):<42} failed: {exc}", flush=True)
                rows.append(dict(surfels=surfels.count, variant=label(v), **v, error=str(exc)))
                continue
            total_seconds = time.perf_counter() - t0
            seconds = g.last_kernel_seconds  # the gather itself; sorting is reported apart
            if reference is None:
                reference = value
            gc = Gatherer(rt, tree, offset=offset, counters=True, fallback_to_stack=False, **v)
            sample = slice(0, min(receivers, 65536))
            order_pos, order_nrm = pos[sample], nrm[sample]
            gc.gather(order_pos, order_nrm, radiance)
            c = gc.last_counters.astype(np.float64)
            visited = c[:, 0]
            union = group_union(c[:, 5])
            if base_time is None and v["traversal"] == "stack" and v["reorder"] == "none":
                base_time = seconds
            row = dict(surfels=surfels.count, nodes=tree.node_count, receivers=receivers,
                       variant=label(v), **v, seconds=seconds, total_seconds=total_seconds,
                       receivers_per_s=receivers / seconds,
                       reorder_seconds=g.last_order_seconds,
                       speedup=(base_time / seconds) if base_time else float("nan"),
                       max_rel_diff=float(np.abs(value - reference).max()
                                          / max(reference.max(), 1e-30)),
                       mean_value=float(value.mean()),
                       **{f"mean_{k}": float(c[:, i].mean())
                          for i, k in enumerate(COUNTER_NAMES[:5])},
                       divergence=float(np.mean(union / np.maximum(visited, 1))),
                       launches=g.last_launches,
                       draw_chunks_per_receiver=gc.last_draw_chunks / c.shape[0],
                       peak_host_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                       device_mib=g.device_bytes / 2**20)
            rows.append(row)
            print(f"  {row['variant']:<42} {seconds:8.3f}s {row['receivers_per_s']:12.0f}/s "
                  f"x{row['speedup']:5.2f}  visited {row['mean_nodes_visited']:7.0f} "
                  f"far {row['mean_far_splats']:6.0f} mid {row['mean_mid_splats']:6.0f} "
                  f"near {row['mean_near_splats']:5.0f} chunks {row['mean_chunks_loaded']:6.0f}"
                  f" div {row['divergence']:5.2f} reorder {row['reorder_seconds']:.2f}s"
                  f" host {row['peak_host_mib']:.0f} MiB dev {row['device_mib']:.0f} MiB"
                  + (f" launches {g.last_launches} drew in "
                     f"{row['draw_chunks_per_receiver']:.0f} chunks/recv"
                     if v["traversal"] == "chunked_constant" else ""), flush=True)
        print(f"  (size done in {time.perf_counter() - t_size:.0f}s)", flush=True)
    # Scaling: time per receiver against surfel count, per variant measured at every size:
    # t ~ surfels^k (log-log) and t = a + b ln(surfels) (logarithmic growth: b relative to a).
    fits, log_fits = {}, {}
    for name in {r["variant"] for r in rows if "error" not in r}:
        pts = [(r["surfels"], r["seconds"] / r["receivers"]) for r in rows
               if r["variant"] == name and "error" not in r]
        if len(pts) >= 2:
            s, t = np.array(pts).T
            fits[name] = float(np.polyfit(np.log(s), np.log(t), 1)[0])
            b, a = np.polyfit(np.log(s), t, 1)
            log_fits[name] = dict(a=float(a), b=float(b))
    return dict(device=rt.info.label, is_gpu=rt.info.is_gpu, host=platform.node(),
                date=time.strftime("%Y-%m-%d"), command=" ".join(sys.argv), rows=rows,
                time_per_receiver_exponent=fits, time_per_receiver_log_fit=log_fits)


def summarize(result: dict) -> None:
    print(f"\n== {result['device']} ==")
    print(f"{'surfels':>9} {'variant':<42} {'s/bounce':>9} {'recv/s':>12} {'speedup':>8}")
    for size in sorted({r["surfels"] for r in result["rows"]}):
        rows = sorted((r for r in result["rows"] if r["surfels"] == size and "error" not in r),
                      key=lambda r: r["seconds"])
        show = rows[:6]
        for family in ("stack/none/", "stack/", "chunked_local/", "chunked_constant/"):
            best = next((r for r in rows if r["variant"].startswith(family)), None)
            if best is not None and best not in show:
                show.append(best)  # the baseline and the best of each family, always
        for r in show:
            print(f"{size:>9} {r['variant']:<42} {r['seconds']:9.3f} "
                  f"{r['receivers_per_s']:12.0f} {r['speedup']:8.2f}")
    print("time per receiver ~ surfels^k, k per variant (k <= 0: no growth with the cloud),"
          " and t = a + b ln(surfels):")
    log_fits = result.get("time_per_receiver_log_fit", {})
    for name, k in sorted(result["time_per_receiver_exponent"].items(), key=lambda p: p[1])[:8]:
        f = log_fits.get(name)
        extra = f"  a = {f['a'] * 1e9:.1f} ns, b = {f['b'] * 1e9:+.1f} ns" if f else ""
        print(f"  {name:<42} k = {k:+.3f}{extra}")
    print("best variant per size, scaled to 1M receivers (target: < 1 s per bounce):")
    for size in sorted({r["surfels"] for r in result["rows"]}):
        ok = [r for r in result["rows"] if r["surfels"] == size and "error" not in r]
        if ok:
            r = min(ok, key=lambda r: r["seconds"])
            per_m = r["seconds"] / r["receivers"] * 1e6
            print(f"  {size:>9} surfels: {r['variant']:<42} {per_m:.3f} s per 1M receivers "
                  f"({'under' if per_m < 1 else 'OVER'} 1 s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default=str(ROOT / "tests/bench/data/cornell_box.npz"))
    ap.add_argument("--sizes", default="100000,1000000,4000000",
                    help="surfel budgets (the Cornell box gets about half as many surfels)")
    ap.add_argument("--receivers", type=int, default=0, help="cap on receivers (0 = all)")
    ap.add_argument("--device", default=None, help="device id or name part (default AUTO)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="fewer variants")
    ap.add_argument("--only", default="", help="comma-separated label parts: run only those "
                    "variants (and the unordered stack baseline)")
    ap.add_argument("--parts", default="", help="comma-separated cube_parts: also run each "
                    "stack variant with the raster cube in that many parts (raster.h)")
    ap.add_argument("--half", action="store_true",
                    help="also run each variant with the half-float raster cube (CUBE_HALF)")
    ap.add_argument("--reduced-above", type=int, default=1_000_000,
                    help="with --quick, sizes of more surfels run the baseline and the best of "
                         "each family only (0: every size)")
    args = ap.parse_args()
    result = run(args)
    summarize(result)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
