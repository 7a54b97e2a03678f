#!/usr/bin/env bash
# Issue 47's evaluation of round 13's networks (2232, 802, 317: validated on the orientation
# circle), seeds 0+, native, at round 12's defaults under the robot's speed limit: the ten rows
# under today's conventions and with random circle phases, the centred and persistent readings,
# Table 4 at 1,024 per shape and case and the targets stage, then
# sim-to-sim of the exported files. Every stage is small (one queue segment is 14 minutes and a
# stage is the unit that resumes): Table 4 runs as blocks of 64 per shape, each its own stage
# of one invocation, so each draws its own seeds (reliability.py folds the stage number into the
# key); tables.py --pool-blocks pools a stage's blocks (NAME_bK) back into one row.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/eval11}"
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[2232,802,317]"
L="env.arm_speed_limit_rad_s=3.1"
P="env.disturbance.circle_phase=random"
R=scripts/experiment1/reliability.py
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
CIRCLES="location_circle=0.05,orientation_circle=20"
WALKS="location_walk=0.2,orientation_walk=20"
stages() { local rows="$1" out="" row; for row in ${rows//,/ }; do out="$out --stage ${row%%=*}=$row:256"; done; echo "$out"; }
blocks() { local name="$1" cells="$2" n="$3" out="" k; for k in $(seq 0 $((n - 1))); do out="$out --stage ${name}_b$k=$cells:64"; done; echo "$out"; }
python $R --label trained --first-seed 0 $(stages "$ROWS") --set init.path=$T --set "$N" --set $L --out "$O"
python $R --label trained_phase --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set "$N" --set $L --set $P --out "$O"
python $R --label trained_phase_centred --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set "$N" --set $L --set $P --set env.disturbance.circle_convention=centred --out "$O"
python $R --label trained_centred --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set "$N" --set $L --set env.disturbance.circle_convention=centred --out "$O"
python $R --label trained_persistent --first-seed 0 $(stages "$WALKS") --set init.path=$T --set "$N" --set $L --set env.disturbance.walk_persistence_s=1 --out "$O"
# Table 4 at 1,024 per shape and case in 16 blocks. (A frozen network on the default physics or
# case C, a friction decrease drawn for no env, runs one episode per shape however many envs it
# gets: round 13's distinct counts. The blocks keep those cells, as the first eight had run when
# that was seen; the targets stage, default physics only, runs 64 per shape once.)
python $R --label trained --first-seed 0 $(blocks table4 "default,A:0.75,B:0.75,C:0.75" 16) --set init.path=$T --set "$N" --set $L --out "$O"
python $R --label trained --first-seed 0 --stage "targets=default@10cw,default@10ccw,default@30cw,default@45ccw,default@60ccw,default@75cw,default@90cw,default@90ccw:64" --set init.path=$T --set "$N" --set $L --out "$O"
cp docs/robustness/experiment3/eval9/pd*.json docs/robustness/experiment3/eval10/pd_phase*.json "$O/"
python scripts/experiment3/tables.py "$O" --pool-blocks --out "$O/tables.md"
S="python scripts/experiment3/sim_to_sim.py --trained $T --networks 2232,802,317 --env-set arm_speed_limit_rad_s=3.1 --out $O/sim_to_sim"
$S --tag _limit_phase --env-set disturbance.circle_phase=random --episodes 32 --rows "$CIRCLES"
$S --tag _limit_phase_centred --env-set disturbance.circle_phase=random --env-set disturbance.circle_convention=centred --episodes 32 --rows "$CIRCLES"
$S --tag _limit --episodes 32 --rows "$WALKS"
$S --tag _limit_persistent --env-set disturbance.walk_persistence_s=1 --episodes 32 --rows "$WALKS"
$S --tag _limit --episodes 16 --rows location_noise_A=0.005,location_noise_B=0.01,orientation_noise_A=2,orientation_noise_B=5
$S --tag _limit_lawC --env-set filter.kind=kalman+lowpass --episodes 16 --rows location_noise_C=0.1,orientation_noise_C=20
