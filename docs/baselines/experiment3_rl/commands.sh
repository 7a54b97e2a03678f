#!/usr/bin/env bash
# Issue 45's "DRL under disturbance": PPO on the ten Tables 5-6 rows at the paper's levels, 64 per
# shape, evaluation seeds 0+, native; the plain PPO of Experiment 2 (runs/exp2-ppo) and, once
# trained, the disturbance-trained PPO (runs/exp3-ppo-disturbed). One stage per row; resumable.
# Usage: bash docs/baselines/experiment3_rl/commands.sh [OUT]   (default runs/exp3-rl-eval)
set -euxo pipefail
cd "$(dirname "$0")/../../.."
O="${1:-runs/exp3-rl-eval}"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
stages() { local out="" row; for row in ${1//,/ }; do out="$out --stage ${row%%=*}=$row:64"; done; echo "$out"; }
for grid in exp2-ppo/ppo exp3-ppo-disturbed/ppo_disturbed; do   # the grid folder / its label's folder
  kind="${grid%%/*}"
  for seed in 0 1 2; do
    run="runs/$grid/seed_$seed"
    [[ -e "$run/summary.json" ]] || { echo "skip $run: not trained yet"; continue; }
    python scripts/experiment1/reliability.py --method rl --run-dir "$run" --label "${kind}_seed$seed" --first-seed 0 $(stages "$ROWS") --out "$O"
  done
done
