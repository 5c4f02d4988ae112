#!/usr/bin/env bash
# Issue 11's measurements on the GPU machine in one command (see DEVELOPERS.md): carry
# [".whl", "out/suite_export"]; results go to $OUT.
#   bash tests/bench/run_bake_on_gpu.sh
# 1. the kernel tests on the NVIDIA device (layouts, twins), 2. bench_bake.py on the GPU and on
# the machine's PoCL, 3. bench_gather.py at 1M x 1M (the baseline and today's best traversal,
# each with the float and the half-float raster cube; PBGI_GATHER_ONLY picks others), 4. the
# accuracy suite's exported bakes on the GPU (errors are computed on the development machine:
# bench_suite.py --exported on the unpacked suite_rgb.tgz).
set -u
# shellcheck source=tests/bench/gpu_env.sh
. "$(dirname "$0")/gpu_env.sh"
OUT=${OUT:-out/gpu}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/card.txt"
python3 -c "import pyopencl as cl; [print(p.name, [d.name for d in p.get_devices()]) for p in cl.get_platforms()]" || exit 1
timeout "${PBGI_TEST_TIMEOUT:-80}" python3 -m pytest tests/cl/test_gather.py -q -p no:cacheprovider \
    -k "${PBGI_GPU_TESTS:-NVIDIA and (half or cube_size or layouts or twin)}" 2>&1 | tail -5
timeout 270 python3 tests/bench/bench_bake.py --device NVIDIA --json "$OUT/bench_bake_gpu.json" \
    > "$OUT/bench_bake_gpu.txt" 2>&1; echo "bench_bake gpu rc=$?"
timeout 60 python3 tests/bench/bench_bake.py --device Portable --scenes cornell \
    --json "$OUT/bench_bake_pocl16.json" > "$OUT/bench_bake_pocl16.txt" 2>&1
timeout 150 python3 tests/bench/bench_gather.py --device NVIDIA --quick --sizes 1000000 \
    --only "${PBGI_GATHER_ONLY:-stack/kdtree/wg64,chunked_local/kdtree/c64/depth_first/wg64}" \
    --half --json "$OUT/bench_gather_gpu.json" > "$OUT/bench_gather_gpu.txt" 2>&1
# Small bakes (a few thousand receivers, as the accuracy suite's) by work-group size.
timeout 60 python3 tests/bench/bench_gather.py --device NVIDIA --quick --sizes 100000 \
    --receivers 8192 --only chunked_local/kdtree/c64/depth_first \
    --json "$OUT/bench_gather_small_gpu.json" > "$OUT/bench_gather_small_gpu.txt" 2>&1
if [ -d out/suite_export ]; then
    timeout 60 python3 tests/bench/bake_exported.py out/suite_export "$OUT/suite" --device NVIDIA \
        > "$OUT/suite.txt" 2>&1
    # The RGB files come back as one archive (the device returns a limited number of files).
    tar -C "$OUT" -czf "$OUT/suite_rgb.tgz" suite && rm -rf "$OUT/suite"
fi
tail -n 200 "$OUT"/bench_bake_gpu.txt "$OUT"/bench_gather_gpu.txt "$OUT"/bench_gather_small_gpu.txt \
    "$OUT"/suite.txt | cut -c1-110
# Everything also as one archive (the device machine returns a limited number of files).
tar -C "$OUT" -czf /tmp/results.tgz . && mv /tmp/results.tgz "$OUT/results.tgz"
find "$OUT" -type f ! -name results.tgz ! -name '*.txt' -delete
