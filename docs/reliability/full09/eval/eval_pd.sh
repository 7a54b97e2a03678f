set -x
cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
S1=A:0.9@20cw,A:0.9@45cw,A:0.9@80cw,A:0.9@20ccw,A:0.9@45ccw,A:0.9@80ccw,B:0.9@20cw,B:0.9@45cw,B:0.9@80cw,B:0.9@20ccw,B:0.9@45ccw,B:0.9@80ccw,C:0.9@20cw,C:0.9@45cw,C:0.9@80cw,C:0.9@20ccw,C:0.9@45ccw,C:0.9@80ccw
python scripts/experiment1/reliability.py --backend mujoco --iterations 3000 --set env.task=full --first-seed 0 --label pd --method pd --stage full09=$S1:256 --out runs/i40/eval
