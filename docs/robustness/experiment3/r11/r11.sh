set -x
cd /work/main
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[1719,454,848]"
O=runs/t47/r11
L="env.arm_speed_limit_rad_s=3.1"
ROWSC="location_noise_C=0.1,orientation_noise_C=20"
R=scripts/experiment1/reliability.py
for g in 0.7715506610215502 0.5 0.35; do
  python $R --label lawC_gain$g --first-seed 800000 --stage "paperC=$ROWSC:64" --set init.path=$T --set "$N" --set $L --set control_law.grasp_position_trust=1 --set control_law.grasp_axis_trust=1 --set control_law.angle_gain=$g --out $O
done
python $R --label pd --method pd --first-seed 800000 --stage "paperC=$ROWSC:64" --set $L --out $O
