#!/usr/bin/env bash
# Issue 23's device call: PPO's three reported seeds and four SAC tuning configs on the device's
# CPUs (native backend, 2 cores each, as on the dev machine), and PPO on MJX on its GPU.
# Two grids; the CPU one holds both specs' labels in one folder each.
set -u
source scripts/gpu/setup.sh > /dev/null
export NETAIF_JAX_CACHE=/tmp/xla
limit=${1:-480}
run_cpu() {  # spec label seed core-index
  JAX_PLATFORMS=cpu taskset -c "$((2 * $4)),$((2 * $4 + 1))" timeout "$limit" python3 -m experiments.cli rl-grid \
    --spec "$1" --out "$OUT/$(basename "$1" .json)" --only "$2" --seeds "$3" > "$OUT/$2_seed$3.log" 2>&1 &
}
run_cpu baselines/specs/experiment2.json ppo 0 0
run_cpu baselines/specs/experiment2.json ppo 1 1
run_cpu baselines/specs/experiment2.json ppo 2 2
i=3
for label in sac_goals_gamma099 sac-her_goals sac-noise_goals sac-her-noise_goals; do
  run_cpu baselines/specs/experiment2_tuning_r2b.json "$label" 101 $i; i=$((i + 1))
done
taskset -c 14-15 timeout "$limit" python3 -m experiments.cli rl-grid --spec baselines/specs/experiment2_gpu.json \
  --out "$OUT/experiment2_gpu" > "$OUT/gpu.log" 2>&1 &
wait
for s in experiment2 experiment2_tuning_r2b experiment2_gpu; do
  [ -d "$OUT/$s" ] && python3 -c "
import sys; from baselines import grid
spec = grid.load_spec(sys.argv[1]); grid.write_tables(spec, sys.argv[2])
print(open(sys.argv[2] + '/summary.md').read())" "baselines/specs/$s.json" "$OUT/$s"
done
for log in "$OUT"/*.log; do echo "== $log"; grep -v "it/s\|warp" "$log" | tail -3 | cut -c1-160; done
tar czf "$OUT/results.tgz" -C "$OUT" $(cd "$OUT" && ls -d experiment2* *.log 2>/dev/null)
rm -rf "$OUT"/experiment2* "$OUT"/*.log
