#!/usr/bin/env bash
# One GPU-machine run comparing the whole bake of an older tree and this one, in one run on one
# card: the NVIDIA kernel tests of the gather, direct light, emitters and enclosure, then
# bench_bake.py (cornell, interior) on both trees. Make the older tree here first, e.g.
#   mkdir -p out/old_repo && git archive a65afbd | tar -x -C out/old_repo
# then carry [".whl", "out/old_repo"] and run `bash tests/bench/run_ab_bake_on_gpu.sh`; results
# go to $OUT. OLD_TREE: the older tree (default out/old_repo); SCENES (default cornell,interior).
set -u
# shellcheck source=tests/bench/gpu_env.sh
. "$(dirname "$0")/gpu_env.sh"
OUT=${OUT:-out/gpu}
OLD_TREE=${OLD_TREE:-out/old_repo}
SCENES=${SCENES:-cornell,interior}
mkdir -p "$OUT"
nvidia-smi -L
timeout 200 python3 -m pytest tests/cl/test_gather.py tests/cl/test_direct.py \
    tests/cl/test_emitters.py tests/cl/test_enclosure.py -q -p no:cacheprovider -k NVIDIA \
    2>&1 | tail -4
for v in old new; do
    if [ "$v" = old ]; then d=$OLD_TREE; else d=$PWD; fi
    [ -d "$d" ] || { echo "no $d: skipped"; continue; }
    (cd "$d" && PYTHONPATH=/tmp/site:$PWD timeout 200 python3 tests/bench/bench_bake.py \
        --device NVIDIA --scenes "$SCENES" --json "$OUT/bench_bake_$v.json" \
        > "$OUT/bench_bake_$v.txt" 2>&1)
    echo "== $v (rc=$?)"; grep "total\|bounces \|gather at\|emission\|direct at" \
        "$OUT/bench_bake_$v.txt" | cut -c1-110
done
