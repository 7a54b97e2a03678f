#!/usr/bin/env bash
# Issue 15's GPU call: the reliability sweep, then the Table 4 grid (1,024 seeds per shape and
# case) of its best configuration and of the earlier sweep's best, on evaluation seeds 0+.
# Every stage has its own time limit and writes into $OUT as it finishes, so a cut call still
# returns what it finished. Usage on the device machine:  bash scripts/gpu/reliability.sh TRIALS
set -u
source scripts/gpu/setup.sh
export NETAIF_JAX_CACHE=/tmp/xla
trials=${1:-64}
mkdir -p "$OUT/rel"
timeout "${SWEEP_S:-240}" python3 -m experiments.cli sweep sweeps/spaces/reliability_gpu.yaml --strategy random \
  --trials "$trials" --batch-trials $((trials * 12)) --out runs/rel_sweep > "$OUT/sweep.log" 2>&1
cp runs/rel_sweep/ranking.csv runs/rel_sweep/best_config.json runs/rel_sweep/results.parquet "$OUT/" 2>/dev/null
grep -v "trial/s" "$OUT/sweep.log" | tail -3 | cut -c1-400
table4="table4=default,A:0.75,B:0.75,C:0.75:1024"
timeout "${EVAL_S:-200}" python3 scripts/experiment1/reliability.py --config runs/rel_sweep/best_config.json --label sweep_reliability \
  --stage "$table4" --out "$OUT/rel" > "$OUT/rel.log" 2>&1
grep -v "it/s" "$OUT/rel.log" | tail -15
timeout "${BEFORE_S:-170}" python3 scripts/experiment1/reliability.py --config docs/sweep_best_config.json --label sweep_median_2026_12_13 \
  --stage "$table4" --out "$OUT/rel" >> "$OUT/rel.log" 2>&1
grep -v "it/s" "$OUT/rel.log" | tail -15
