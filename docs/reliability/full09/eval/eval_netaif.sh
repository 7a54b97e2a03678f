set -x
# usage: P=5 bash runs/i40/eval_netaif.sh   (P: the essential_patience the rule chose; 1 = defaults)
cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
S1=A:0.9@20cw,A:0.9@45cw,A:0.9@80cw,A:0.9@20ccw,A:0.9@45ccw,A:0.9@80ccw,B:0.9@20cw,B:0.9@45cw,B:0.9@80cw,B:0.9@20ccw,B:0.9@45ccw,B:0.9@80ccw,C:0.9@20cw,C:0.9@45cw,C:0.9@80cw,C:0.9@20ccw,C:0.9@45ccw,C:0.9@80ccw
python scripts/experiment1/reliability.py --backend mujoco --iterations 3000 --set env.task=full --set network.essential_patience=$P --first-seed 0 --label netaif --batch-envs 4608 --stage full09=$S1:256 --stage fulldefault=default:512 --out runs/i40/eval
python scripts/experiment1/reliability.py --backend mujoco --iterations 2000 --set network.essential_patience=$P --first-seed 0 --label netaif --batch-envs 4096 --stage table4=default,A:0.75,B:0.75,C:0.75:1024 --stage dev09=A:0.9,B:0.9,C:0.9:512 --out runs/i40/eval
