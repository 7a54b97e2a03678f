#!/usr/bin/env bash
# Issue 15's evaluation call (no sweep): a candidate configuration on the Table 4 grid (1,024
# seeds per shape and case) and beyond it (targets 10-90 deg both ways, deviation 0.9; 512
# seeds), then the earlier sweep's best on the same Table 4 grid and seeds, for before/after.
# Each stage is time-limited and written into $OUT as it finishes.
#   bash scripts/gpu_reliability_eval.sh CANDIDATE.json
set -u
source scripts/gpu_setup.sh
export NETAIF_JAX_CACHE=/tmp/xla
candidate=${1:-docs/reliability/candidate_growth03.json}
mkdir -p "$OUT/rel"
table4="table4=default,A:0.75,B:0.75,C:0.75:1024"
beyond="beyond=default@10cw,default@10ccw,default@30ccw,default@60cw,default@90cw,default@90ccw,A:0.9,B:0.9,C:0.9:512"
timeout "${NEW_S:-300}" python3 scripts/reliability.py --config "$candidate" --label candidate \
  --stage "$table4" --stage "$beyond" --out "$OUT/rel" > "$OUT/rel.log" 2>&1
grep -v "it/s" "$OUT/rel.log" | grep -v "^| ---\|^| config" | cut -c1-200 | tail -50
timeout "${BEFORE_S:-160}" python3 scripts/reliability.py --config docs/sweep_best_config.json \
  --label before_sweep_best --stage "$table4" --out "$OUT/rel" >> "$OUT/rel.log" 2>&1
grep -v "it/s" "$OUT/rel.log" | grep "before_sweep_best\|wall" | cut -c1-200 | tail -14
