#!/usr/bin/env bash
# One GPU-machine run for an engine change (see DEVELOPERS.md, "The GPU machine"): the NVIDIA
# kernel tests, bench_bake.py, and the gather on the interior's cloud for an older tree and this
# one, in one run on one card. Make the older tree here first, e.g.
#   mkdir -p out/old_repo && git archive 2796053 | tar -x -C out/old_repo
# then carry [".whl", "out/old_repo"] and run `bash tests/bench/run_ab_on_gpu.sh`; results go
# to $OUT. OLD_TREE: the older tree (default out/old_repo).
set -u
# shellcheck source=tests/bench/gpu_env.sh
. "$(dirname "$0")/gpu_env.sh"
OUT=${OUT:-out/gpu}
OLD_TREE=${OLD_TREE:-out/old_repo}
mkdir -p "$OUT"
nvidia-smi -L
timeout 150 python3 -m pytest tests/cl/test_gather.py tests/cl/test_gather_vs_raytrace.py -q \
    -p no:cacheprovider -k NVIDIA 2>&1 | tail -4
timeout 240 python3 tests/bench/bench_bake.py --device NVIDIA --json "$OUT/bench_bake_gpu.json" \
    > "$OUT/bench_bake_gpu.txt" 2>&1; echo "bench_bake rc=$?"
tail -40 "$OUT/bench_bake_gpu.txt" | cut -c1-130
for v in old new; do
    if [ "$v" = old ]; then d=$OLD_TREE; else d=$PWD; fi
    [ -d "$d" ] || { echo "no $d: skipped"; continue; }
    (cd "$d" && PYTHONPATH=/tmp/site:$PWD timeout 100 python3 tests/bench/bench_gather.py \
        --device NVIDIA --scene tests/bench/data/interior.scene.npz --sizes 1000000 \
        --receivers 1000000 --quick --only stack/morton --json "$OUT/gather_$v.json" \
        > "$OUT/gather_$v.txt" 2>&1)
    echo "== $v"; tail -7 "$OUT/gather_$v.txt" | cut -c1-130
done
