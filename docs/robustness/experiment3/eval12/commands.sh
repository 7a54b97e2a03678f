#!/usr/bin/env bash
# Issue 47's evaluation at the trained protocol's defaults after round 14, seeds 0+, native, under
# the robot's speed limit: `--set init.path=T` and nothing else of the start, so the networks are
# the folder's deployment.json (round 13's 2232, 802, 317), the release round 14's (5 cm, 0.5 s),
# the cap, lead and case-C law rounds 9-12's. The ten rows under today's conventions and with
# random circle phases, the centred and persistent readings, Table 4 at 1,024 per shape and case
# (16 blocks of 64) and the targets stage. PD's stages are eval9's and eval10's (the same seeds
# and settings; PD has no release). Sim-to-sim of the exported files: sim_to_sim.sh.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/eval12}"
T=docs/robustness/experiment3/trained_seed100000
L="env.arm_speed_limit_rad_s=3.1"
P="env.disturbance.circle_phase=random"
R=scripts/experiment1/reliability.py
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
CIRCLES="location_circle=0.05,orientation_circle=20"
WALKS="location_walk=0.2,orientation_walk=20"
stages() { local rows="$1" out="" row; for row in ${rows//,/ }; do out="$out --stage ${row%%=*}=$row:256"; done; echo "$out"; }
blocks() { local name="$1" cells="$2" n="$3" out="" k; for k in $(seq 0 $((n - 1))); do out="$out --stage ${name}_b$k=$cells:64"; done; echo "$out"; }
python $R --label trained --first-seed 0 $(stages "$ROWS") --set init.path=$T --set $L --out "$O"
python $R --label trained_phase --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set $L --set $P --out "$O"
python $R --label trained_persistent --first-seed 0 $(stages "$WALKS") --set init.path=$T --set $L --set env.disturbance.walk_persistence_s=1 --out "$O"
python $R --label trained_phase_centred --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set $L --set $P --set env.disturbance.circle_convention=centred --out "$O"
python $R --label trained_centred --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set $L --set env.disturbance.circle_convention=centred --out "$O"
python $R --label trained --first-seed 0 $(blocks table4 "default,A:0.75,B:0.75,C:0.75" 16) --set init.path=$T --set $L --out "$O"
python $R --label trained --first-seed 0 --stage "targets=default@10cw,default@10ccw,default@30cw,default@45ccw,default@60ccw,default@75cw,default@90cw,default@90ccw:64" --set init.path=$T --set $L --out "$O"
cp docs/robustness/experiment3/eval9/pd*.json docs/robustness/experiment3/eval10/pd_phase*.json "$O/"
python scripts/experiment3/tables.py "$O" --pool-blocks --out "$O/tables.md"
