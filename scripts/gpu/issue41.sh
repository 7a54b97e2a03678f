#!/usr/bin/env bash
# Issue 41 in one device call (~9 minutes, .whl carried; see scripts/gpu/setup.sh):
#   1. the capsule circle's Table 4 grid on MJX (1,024 per shape and case) with native MuJoCo on
#      the host's other cores beside it (scripts/gpu/circle.sh);
#   2. the NetAIF loop and bare mjx.step at 16,384 envs (scripts/bench.py, loop part only).
# Results under $OUT: circle.tgz, summary.md, BENCHMARKS.json, circle.log, bench.log.
set -o pipefail
export PYTHONUNBUFFERED=1
source scripts/gpu/setup.sh
nvidia-smi -L
echo "setup done t=${SECONDS}s"
C=/tmp/c
(VARIANTS="capsule=env.scene.circle_geom=capsule" SEEDS=1024 LIMIT_S=300 OUT=$C bash scripts/gpu/circle.sh > "$OUT/circle.log" 2>&1)
cp $C/circle.tgz $C/table4/summary.md "$OUT/" 2>/dev/null
echo "circle done t=${SECONDS}s"
cat "$OUT/summary.md"
timeout 215 python3 scripts/bench.py --sizes 16384 --only loop --which bare netaif --time-budget-s 190 \
  --out "$OUT/BENCHMARKS.json" --markdown '' --plots '' > "$OUT/bench.log" 2>&1
echo "bench rc=$? t=${SECONDS}s"
tail -5 "$OUT/bench.log"
