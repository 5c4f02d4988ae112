#!/usr/bin/env bash
# One GPU-machine run for the raster cube in parts (raster.h CUBE_PARTS, issue 11): the NVIDIA
# kernel tests, the gather alone on the interior's cloud at three receiver counts with the cube
# in 1, 2, 3, 6 and 12 parts, and the whole bake with each, in one run on one card.
# Carry [".whl"] and run `bash tests/bench/run_parts_on_gpu.sh`; results go to $OUT.
set -u
# shellcheck source=tests/bench/gpu_env.sh
. "$(dirname "$0")/gpu_env.sh"
OUT=${OUT:-out/gpu}
PARTS=${PARTS:-2,3,6,12}
mkdir -p "$OUT"
nvidia-smi -L
timeout 150 python3 -m pytest tests/cl/test_gather.py tests/cl/test_gather_vs_raytrace.py -q \
    -p no:cacheprovider -k NVIDIA 2>&1 | tail -4
for n in 20000 100000 1000000; do
    timeout 150 python3 tests/bench/bench_gather.py --device NVIDIA \
        --scene tests/bench/data/interior.scene.npz --sizes 1000000 --receivers $n --quick \
        --only stack/morton --parts "$PARTS" --json "$OUT/gather_parts_$n.json" \
        > "$OUT/gather_parts_$n.txt" 2>&1
    echo "== gather, $n receivers (rc=$?)"; grep "stack/" "$OUT/gather_parts_$n.txt" | cut -c1-100
done
timeout 240 python3 tests/bench/bench_bake.py --device NVIDIA --scenes cornell,interior \
    --cube-parts "1,$PARTS" --json "$OUT/bench_bake_parts.json" > "$OUT/bench_bake_parts.txt" 2>&1
echo "bench_bake rc=$?"
grep "total\|bounces \|gather at\|emission" "$OUT/bench_bake_parts.txt" | cut -c1-120
