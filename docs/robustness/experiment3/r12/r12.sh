# Round 12 (issue 47): a frozen start's command cap under the robot's speed limit.
# Rule: docs/robustness/README.md, "Round 12". Resumable: each stage file is written as it finishes.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[1719,454,848]"
O="${1:-runs/t47/r12}"
L="env.arm_speed_limit_rad_s=3.1"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
WALKS="location_walk=0.2,orientation_walk=20"
P="env.disturbance.walk_persistence_s=1"
R=scripts/experiment1/reliability.py
for cap in 0 3.1 1.5; do
  python $R --label cap$cap --first-seed 900000 --stage "paper=$ROWS:32" --set init.path=$T --set "$N" --set $L --set init.speed_limit_command_cap=$cap --out "$O"
  python $R --label cap$cap --first-seed 900000 --stage "persistent=$WALKS:32" --set init.path=$T --set "$N" --set $L --set $P --set init.speed_limit_command_cap=$cap --out "$O"
done
python $R --label pd --method pd --first-seed 900000 --stage "paper=$ROWS:32" --set $L --out "$O"
python $R --label pd --method pd --first-seed 900000 --stage "persistent=$WALKS:32" --set $L --set $P --out "$O"
# The rule's undisturbed check, for every candidate (seeds 910000+, 64 per shape and case):
for cap in 3.1 1.5; do
  python $R --label cap$cap --first-seed 910000 --stage "table4=default,A:0.75,B:0.75,C:0.75:64" --set init.path=$T --set "$N" --set $L --set init.speed_limit_command_cap=$cap --out "$O"
done
python scripts/experiment3/tables.py "$O" --out "$O/tables.md"
