set -x
cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
while pgrep -f "runs/t37/r8.sh" > /dev/null; do sleep 10; done
T=docs/robustness/experiment3/trained_seed100000
N="init.networks=[1719,454,848]"
O=runs/t37/eval8
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
python scripts/experiment1/reliability.py --label trained_validated --first-seed 0 --stage "paper=$ROWS,default,location_walk=0.05,location_walk=0.1,location_walk=0.15:256" --set init.path=$T --set "$N" --out $O
python scripts/experiment1/reliability.py --label trained_validated_lawC --first-seed 0 --stage "paperC=location_noise_C=0.1,orientation_noise_C=20:256" --set init.path=$T --set "$N" --set control_law.grasp_position_trust=1 --set control_law.grasp_axis_trust=1 --out $O
python scripts/experiment1/reliability.py --label pd --method pd --first-seed 0 --stage "walk=location_walk=0.05,location_walk=0.1,location_walk=0.15:256" --out $O
python scripts/experiment1/reliability.py --label trained_validated --first-seed 0 --stage "table4=default,A:0.75,B:0.75,C:0.75:1024" --stage "targets=default@10cw,default@10ccw,default@30cw,default@45ccw,default@60ccw,default@75cw,default@90cw,default@90ccw:512" --set init.path=$T --set "$N" --out $O
