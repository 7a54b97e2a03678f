set -x
cd /work/main
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[1719,454,848]"
O=runs/t47/r9
L="env.arm_speed_limit_rad_s=3.1"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,orientation_noise_A=2,orientation_noise_B=5"
ROWSC="location_noise_C=0.1,orientation_noise_C=20"
R=scripts/experiment1/reliability.py
for lead in 0 0.1 0.2; do
  python $R --label tr_lim_lead$lead --first-seed 100000 --stage "paper=$ROWS:32" --set init.path=$T --set "$N" --set $L --set control_law.lead_time_s=$lead --out $O
  python $R --label tr_lim_lead$lead --first-seed 100000 --stage "paperC=$ROWSC:32" --set init.path=$T --set "$N" --set $L --set control_law.lead_time_s=$lead --set control_law.grasp_position_trust=1 --set control_law.grasp_axis_trust=1 --out $O
done
for lead in 0 0.2; do
  python $R --label pd_lim_lead$lead --method pd --first-seed 100000 --stage "paper=$ROWS,$ROWSC:32" --set $L --set control_law.lead_time_s=$lead --out $O
done
# The rule's undisturbed check of the winner (seeds 200000+, 64 per shape and case):
python $R --label tr_lim_lead0.1 --first-seed 200000 --stage "table4=default,A:0.75,B:0.75,C:0.75:64" --set init.path=$T --set "$N" --set $L --set control_law.lead_time_s=0.1 --out $O
