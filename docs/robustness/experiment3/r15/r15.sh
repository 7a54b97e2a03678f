#!/usr/bin/env bash
# Issue 47, round 15 (rule: docs/robustness/README.md, "Round 15", written before any run):
# letting go sooner (init.release_distance_m, init.release_after_s). Round 13's networks at round
# 12's defaults under the speed limit; tuning seeds only (1600000+). Candidates s0 = (5 cm, 0.5 s),
# today's default; s1 = (5 cm, 0.2 s); s2 = (3 cm, 0.25 s); PD beside them on the same seeds and
# settings. Resumable: a written stage is skipped.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/r15}"
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[2232,802,317]"
L="env.arm_speed_limit_rad_s=3.1"
P="env.disturbance.circle_phase=random"
W="env.disturbance.walk_persistence_s=1"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
WALKS="location_walk=0.2,orientation_walk=20"
R=scripts/experiment1/reliability.py
declare -A RELEASE=([s0]="--set init.release_distance_m=0.05 --set init.release_after_s=0.5"
                    [s1]="--set init.release_distance_m=0.05 --set init.release_after_s=0.2"
                    [s2]="--set init.release_distance_m=0.03 --set init.release_after_s=0.25")
for c in s0 s1 s2; do
  python $R --label $c --first-seed 1600000 --stage "paper=$ROWS:32" --set init.path=$T --set "$N" --set $L --set $P ${RELEASE[$c]} --out "$O"
  python $R --label ${c}_persistent --first-seed 1600000 --stage "walks=$WALKS:32" --set init.path=$T --set "$N" --set $L --set $W ${RELEASE[$c]} --out "$O"
done
python $R --label pd --method pd --first-seed 1600000 --stage "paper=$ROWS:32" --set $L --set $P --out "$O"
python $R --label pd_persistent --method pd --first-seed 1600000 --stage "walks=$WALKS:32" --set $L --set $W --out "$O"
# Table 4 under a candidate that could win (rule: at least 99.5% in every cell), seeds 1610000+.
for c in ${TABLE4:-s1 s2}; do
  python $R --label $c --first-seed 1610000 --stage "table4=default,A:0.75,B:0.75,C:0.75:64" --set init.path=$T --set "$N" --set $L ${RELEASE[$c]} --out "$O"
done
python scripts/experiment3/tables.py "$O" --out "$O/tables.md"
