#!/usr/bin/env bash
# Issue 47, round 13 (rule: docs/robustness/README.md, "Round 13", written before its runs):
# the deployed networks validated on the orientation circle (random phase). Tuning seeds only
# (1300000+). Resumable: selection stages and judge stages skip what is already written.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/r13}"
T=docs/robustness/experiment3/trained_seed100000
L="env.arm_speed_limit_rad_s=3.1"
P="env.disturbance.circle_phase=random"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
R=scripts/experiment1/reliability.py
python scripts/experiment3/select_networks.py --trained $T --set env.disturbance.orientation_circle_amplitude_deg=20 \
  --set $P --set $L --first-seed 1300000 --top 16 --episodes 16 --out "$O/select"
C1=$(python -c "import json,sys;print(json.load(open(sys.argv[1]))['init_networks'])" "$O/select/select.json" | tr -d ' ')
python $R --label c0 --first-seed 1310000 --stage "paper=$ROWS:32" --set init.path=$T --set "init.networks=[1719,454,848]" --set $L --set $P --out "$O"
python $R --label c1 --first-seed 1310000 --stage "paper=$ROWS:32" --set init.path=$T --set "init.networks=$C1" --set $L --set $P --out "$O"
python $R --label pd --method pd --first-seed 1310000 --stage "paper=$ROWS:32" --set $L --set $P --out "$O"
python $R --label c1 --first-seed 1320000 --stage "table4=default,A:0.75,B:0.75,C:0.75:64" --set init.path=$T --set "init.networks=$C1" --set $L --out "$O"
