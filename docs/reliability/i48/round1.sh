#!/usr/bin/env bash
# Issue 48, round 1 (rule: docs/reliability/README.md, "Issue 48"): the angle error's clip
# (control_law.max_angle_error_rad) as a sub-goal for long turns. Tuning seeds only. Resumable.
# Usage: bash docs/reliability/i48/round1.sh [OUT]   (default runs/i48/r1)
set -euxo pipefail
cd "$(dirname "$0")/../../.."
O="${1:-runs/i48/r1}"
R=scripts/experiment1/reliability.py
S80=A:0.9@80cw,A:0.9@80ccw,B:0.9@80cw,B:0.9@80ccw,C:0.9@80cw,C:0.9@80ccw
S1=A:0.9@20cw,A:0.9@45cw,A:0.9@20ccw,A:0.9@45ccw,B:0.9@20cw,B:0.9@45cw,B:0.9@20ccw,B:0.9@45ccw,C:0.9@20cw,C:0.9@45cw,C:0.9@20ccw,C:0.9@45ccw
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
# One stage per cell (a few minutes each), so a process killed mid-way loses one cell at most.
stages() { local name="$1" cells="$2" n="$3" out="" k=0 cell; for cell in ${cells//,/ }; do out="$out --stage ${name}_$k=$cell:$n"; k=$((k + 1)); done; echo "$out"; }
for clip in 0 0.8 0.5; do
  python $R --iterations 3000 --set env.task=full --set control_law.max_angle_error_rad=$clip --first-seed 100000 --label clip$clip $(stages s80 "$S80" 64) --out "$O"
done
# The checks, for every candidate (the rule reads them only for the winner):
for clip in 0 0.8 0.5; do
  python $R --iterations 3000 --set env.task=full --set control_law.max_angle_error_rad=$clip --first-seed 100000 --label clip$clip $(stages s1 "$S1" 64) --stage fulldefault=default:128 --out "$O"
  python $R --iterations 2000 --set control_law.max_angle_error_rad=$clip --first-seed 100000 --label clip$clip $(stages table4 default,A:0.75,B:0.75,C:0.75 128) $(stages dev09 A:0.9,B:0.9,C:0.9 64) $(stages targets default@10cw,default@10ccw,default@30cw,default@45ccw,default@60ccw,default@75cw,default@90cw,default@90ccw 64) $(stages paper "$ROWS" 32) --out "$O"
done
