#!/usr/bin/env bash
# Experiment 3 on evaluation seeds 0+ after rounds 9-11 (issue 47): the trained protocol at its
# defaults under the robot's speed limit (frozen, round 8's networks; the lead and case C's law come
# from init.*), and PD under the same limit, 256 per shape and row; today's conventions, then the
# two new readings on the rows they change. Resumable: finished stages are skipped.
# Usage: bash docs/robustness/experiment3/eval9/commands.sh [OUT]   (default runs/t47/eval9)
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/eval9}"
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[1719,454,848]"
L="env.arm_speed_limit_rad_s=3.1"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
CIRCLES="location_circle=0.05,orientation_circle=20"
WALKS="location_walk=0.2,orientation_walk=20"
R=scripts/experiment1/reliability.py
# One stage per row (768 envs, a minute or two each), so a process killed mid-way loses one row at most.
stages() { local rows="$1" out="" row; for row in ${rows//,/ }; do out="$out --stage ${row%%=*}=$row:256"; done; echo "$out"; }
python $R --label trained --first-seed 0 $(stages "$ROWS") --set init.path=$T --set "$N" --set $L --out "$O"
python $R --label pd --method pd --first-seed 0 $(stages "$ROWS") --set $L --out "$O"
python $R --label trained_centred --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set "$N" --set $L --set env.disturbance.circle_convention=centred --out "$O"
python $R --label pd_centred --method pd --first-seed 0 $(stages "$CIRCLES") --set $L --set env.disturbance.circle_convention=centred --out "$O"
python $R --label trained_persistent --first-seed 0 $(stages "$WALKS") --set init.path=$T --set "$N" --set $L --set env.disturbance.walk_persistence_s=1 --out "$O"
python $R --label pd_persistent --method pd --first-seed 0 $(stages "$WALKS") --set $L --set env.disturbance.walk_persistence_s=1 --out "$O"
# A row without per-env randomness (the circles) repeats one episode per deployed network: n is
# one network per shape above. Here each env gets its own converged network of its shape
# (init.assignment sample_per_shape, from all stored networks), so n counts distinct networks.
python $R --label trained_sampled --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set init.assignment=sample_per_shape --set $L --out "$O"
python $R --label trained_sampled_centred --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set init.assignment=sample_per_shape --set $L --set env.disturbance.circle_convention=centred --out "$O"
