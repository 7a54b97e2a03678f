set -x
cd /work/main
T=docs/robustness/experiment3/trained_seed100000
O=runs/t47/r10
L="env.arm_speed_limit_rad_s=3.1"
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
R=scripts/experiment1/reliability.py
C1=$(python -c "import json;print(json.load(open('runs/t47/select_oriC/select.json'))['init_networks'])" | tr -d ' ')
python $R --label c0 --first-seed 600000 --stage "paper=$ROWS:32" --set init.path=$T --set "init.networks=[1719,454,848]" --set $L --out $O
python $R --label c1 --first-seed 600000 --stage "paper=$ROWS:32" --set init.path=$T --set "init.networks=$C1" --set $L --out $O
python $R --label pd --method pd --first-seed 600000 --stage "paper=$ROWS:32" --set $L --out $O
