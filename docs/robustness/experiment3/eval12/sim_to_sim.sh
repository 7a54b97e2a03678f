#!/usr/bin/env bash
# Sim-to-sim at the defaults (eval12 and eval13 run it): the files `netaif export --mode frozen` writes from the folder
# (its deployment.json's networks, round 14's release, under the speed limit), NumPy runtime on
# native MuJoCo, seeds 0+, 32 episodes per shape on each motion row (16 on the noise rows).
# Resumable: a written row is skipped.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/eval12}"
T=docs/robustness/experiment3/trained_seed100000
CIRCLES="location_circle=0.05,orientation_circle=20"
WALKS="location_walk=0.2,orientation_walk=20"
S="python scripts/experiment3/sim_to_sim.py --trained $T --env-set arm_speed_limit_rad_s=3.1 --out $O/sim_to_sim"
$S --tag _limit_phase --env-set disturbance.circle_phase=random --episodes 32 --rows "$CIRCLES"
$S --tag _limit --episodes 32 --rows "$WALKS"
$S --tag _limit_persistent --env-set disturbance.walk_persistence_s=1 --episodes 32 --rows "$WALKS"
$S --tag _limit_phase_centred --env-set disturbance.circle_phase=random --env-set disturbance.circle_convention=centred --episodes 32 --rows "$CIRCLES"
$S --tag _limit_lawC --env-set filter.kind=kalman+lowpass --episodes 16 --rows location_noise_C=0.1,orientation_noise_C=20
