#!/usr/bin/env bash
# Issue 47, a row's n: under today's circles (phase zero) a frozen network's circle row is one
# deterministic episode per shape (its 256 envs are copies; tables.md counts them once). With
# env.disturbance.circle_phase=random each env starts its circle at a drawn phase, so the row's
# envs are distinct episodes of the same motion. Trained protocol (round 12's defaults) and PD,
# both circle conventions, seeds 0+, 256 per shape. Resumable, one stage file at a time.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/eval10}"
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[1719,454,848]"
L="env.arm_speed_limit_rad_s=3.1"
P="env.disturbance.circle_phase=random"
C="env.disturbance.circle_convention=centred"
S="--stage location_circle=location_circle=0.05:256 --stage orientation_circle=orientation_circle=20:256"
R=scripts/experiment1/reliability.py
python $R --label trained_phase --first-seed 0 $S --set init.path=$T --set "$N" --set $L --set $P --out "$O"
python $R --label pd_phase --method pd --first-seed 0 $S --set $L --set $P --out "$O"
python $R --label trained_phase_centred --first-seed 0 $S --set init.path=$T --set "$N" --set $L --set $P --set $C --out "$O"
python $R --label pd_phase_centred --method pd --first-seed 0 $S --set $L --set $P --set $C --out "$O"
