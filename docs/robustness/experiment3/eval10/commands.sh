# Issue 47's evaluation under round 12's default cap (init.speed_limit_command_cap = 3.1): the
# trained protocol's rows on seeds 0+ (PD's rows are eval9's: PD reads no init option), Table 4
# at 1,024 per shape and case, and the targets stage. Resumable, one stage file at a time.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
O="${1:-runs/t47/eval10}"
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[1719,454,848]"
L="env.arm_speed_limit_rad_s=3.1"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
CIRCLES="location_circle=0.05,orientation_circle=20"
WALKS="location_walk=0.2,orientation_walk=20"
R=scripts/experiment1/reliability.py
stages() { local rows="$1" out="" row; for row in ${rows//,/ }; do out="$out --stage ${row%%=*}=$row:256"; done; echo "$out"; }
python $R --label trained --first-seed 0 $(stages "$ROWS") --set init.path=$T --set "$N" --set $L --out "$O"
python $R --label trained_centred --first-seed 0 $(stages "$CIRCLES") --set init.path=$T --set "$N" --set $L --set env.disturbance.circle_convention=centred --out "$O"
python $R --label trained_persistent --first-seed 0 $(stages "$WALKS") --set init.path=$T --set "$N" --set $L --set env.disturbance.walk_persistence_s=1 --out "$O"
python $R --label trained --first-seed 0 --stage "table4=default,A:0.75,B:0.75,C:0.75:1024" --set init.path=$T --set "$N" --set $L --out "$O"
python $R --label trained --first-seed 0 --stage "targets=default@10cw,default@10ccw,default@30cw,default@45ccw,default@60ccw,default@75cw,default@90cw,default@90ccw:512" --set init.path=$T --set "$N" --set $L --out "$O"
cp docs/robustness/experiment3/eval9/pd*.json "$O/"
python scripts/experiment3/tables.py "$O" --out "$O/tables.md"
