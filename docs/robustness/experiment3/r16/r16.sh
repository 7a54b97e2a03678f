#!/usr/bin/env bash
# Issue 47, round 16 (rule: docs/robustness/README.md, "Round 16", written before any run): the
# release reads the law's own estimate of the handle (init.release_reads law) or the observed one.
# Round 13's networks, round 15's release (5 cm, 0.2 s), under the speed limit; tuning seeds only
# (1700000+). Resumable: a written stage is skipped.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/r16}"
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[2232,802,317]"
L="env.arm_speed_limit_rad_s=3.1"
P="env.disturbance.circle_phase=random"
W="env.disturbance.walk_persistence_s=1"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
WALKS="location_walk=0.2,orientation_walk=20"
R=scripts/experiment1/reliability.py
declare -A READS=([t0]=observed [t1]=law)
for c in t0 t1; do
  S="--set init.release_distance_m=0.05 --set init.release_after_s=0.2 --set init.release_reads=${READS[$c]}"
  python $R --label $c --first-seed 1700000 --stage "paper=$ROWS:32" --set init.path=$T --set "$N" --set $L --set $P $S --out "$O"
  python $R --label ${c}_persistent --first-seed 1700000 --stage "walks=$WALKS:32" --set init.path=$T --set "$N" --set $L --set $W $S --out "$O"
done
python $R --label pd --method pd --first-seed 1700000 --stage "paper=$ROWS:32" --set $L --set $P --out "$O"
python $R --label pd_persistent --method pd --first-seed 1700000 --stage "walks=$WALKS:32" --set $L --set $W --out "$O"
python scripts/experiment3/tables.py "$O" --out "$O/tables.md"
