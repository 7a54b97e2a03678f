#!/usr/bin/env bash
# The MJX side of a reliability evaluation (issues 15 and 24; no sweep): a candidate configuration
# on the Table 4 grid (1,024 seeds per shape and case) and beyond it (targets 10-90 deg both ways,
# deviation 0.9; 512 seeds), then a "before" configuration on the same Table 4 grid and seeds.
# The stages are the native evaluation's (docs/reliability/README.md), so the two backends sit
# side by side. Each stage is time-limited and written into $OUT as it finishes.
#   bash scripts/gpu/reliability_eval.sh [CANDIDATE.json [BEFORE.json]]
set -u
source scripts/gpu/setup.sh
export NETAIF_JAX_CACHE=/tmp/xla
candidate=${1:-docs/reliability/defaults_round2.json}
before=${2:-docs/reliability/defaults_before_issue24.json}
mkdir -p "$OUT/rel"
table4="table4=default,A:0.75,B:0.75,C:0.75:1024"
targets="targets=default@10cw,default@10ccw,default@30cw,default@45ccw,default@60ccw,default@75cw,default@90cw,default@90ccw:512"
deviation09="deviation09=A:0.9,B:0.9,C:0.9:512"
timeout "${NEW_S:-300}" python3 scripts/experiment1/reliability.py --backend mjx --config "$candidate" --label candidate \
  --stage "$table4" --stage "$targets" --stage "$deviation09" --out "$OUT/rel" > "$OUT/rel.log" 2>&1
grep -v "it/s" "$OUT/rel.log" | grep -v "^| ---\|^| config" | cut -c1-200 | tail -50
timeout "${BEFORE_S:-160}" python3 scripts/experiment1/reliability.py --backend mjx --config "$before" \
  --label before --stage "$table4" --out "$OUT/rel" >> "$OUT/rel.log" 2>&1
grep -v "it/s" "$OUT/rel.log" | grep "before\|wall" | cut -c1-200 | tail -14
