#!/usr/bin/env bash
# Issue 47, sim-to-sim under eval10's protocol: the exported files (netaif export --mode frozen,
# the networks init.networks picks per shape, under the robot's speed limit: round 12's command
# cap 3.1 and round 9's 0.1 s lead ride in the file) run by the NumPy runtime on native MuJoCo,
# episodes from seed 0, beside eval10's JAX rows. No choice is made from these numbers.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-docs/robustness/experiment3/sim_to_sim_eval10}"
S="python scripts/experiment3/sim_to_sim.py --trained docs/robustness/experiment3/trained_seed100000 --networks 1719,454,848 --env-set arm_speed_limit_rad_s=3.1 --out $O"
MOTION="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20"
NOISE="location_noise_A=0.005,location_noise_B=0.01,orientation_noise_A=2,orientation_noise_B=5"
$S --tag _limit --episodes 32 --rows "$MOTION"
$S --tag _limit_phase --env-set disturbance.circle_phase=random --episodes 32 --rows location_circle=0.05,orientation_circle=20
$S --tag _limit_phase_centred --env-set disturbance.circle_phase=random --env-set disturbance.circle_convention=centred --episodes 32 --rows location_circle=0.05,orientation_circle=20
$S --tag _limit_persistent --env-set disturbance.walk_persistence_s=1 --episodes 32 --rows location_walk=0.2,orientation_walk=20
$S --tag _limit --episodes 16 --rows "$NOISE"
# Case C's rows: the file exported under filter case C takes case C's whole law (init.law_by_filter:
# grasp trusts 1, 1 and round 11's angle gain 0.35), as the JAX rows do. (A first run named the
# trusts alone with --law-set and so kept the old angle gain: 94.5% on orientation noise C; replaced.)
$S --tag _limit_lawC --env-set filter.kind=kalman+lowpass --episodes 16 --rows location_noise_C=0.1,orientation_noise_C=20
