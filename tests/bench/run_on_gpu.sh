#!/usr/bin/env bash
# Run the kernel tests and the gather benchmark on the GPU machine (see DEVELOPERS.md, "The
# GPU machine"): carry [".whl"], results go to $OUT.
#   bash tests/bench/run_on_gpu.sh [bench arguments...]
# PBGI_GPU_TESTS: the test files to run first (default tests/cl; "none" skips them).
# PBGI_BENCH_NAME: stem of the JSON and text written under $OUT (default bench_gather_gpu).
set -u
# shellcheck source=tests/bench/gpu_env.sh
. "$(dirname "$0")/gpu_env.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
python3 -c "import pyopencl as cl; [print(p.name, [d.name for d in p.get_devices()]) for p in cl.get_platforms()]" || exit 1
OUT=${OUT:-out}
mkdir -p "$OUT"
if [ "${PBGI_GPU_TESTS:-tests/cl}" != none ]; then
    # shellcheck disable=SC2086
    timeout 240 python3 -m pytest ${PBGI_GPU_TESTS:-tests/cl} -q -p no:cacheprovider \
        -k "NVIDIA" 2>&1 | tail -15
fi
name=${PBGI_BENCH_NAME:-bench_gather_gpu}
python3 tests/bench/bench_gather.py --device NVIDIA --json "$OUT/$name.json" "$@" \
    2>&1 | tee "$OUT/$name.txt"
