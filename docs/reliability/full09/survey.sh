set -x
cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
CELLS=A:0.9@20cw,A:0.9@45cw,A:0.9@80cw,A:0.9@20ccw,A:0.9@45ccw,A:0.9@80ccw,B:0.9@20cw,B:0.9@45cw,B:0.9@80cw,B:0.9@20ccw,B:0.9@45ccw,B:0.9@80ccw,C:0.9@20cw,C:0.9@45cw,C:0.9@80cw,C:0.9@20ccw,C:0.9@45ccw,C:0.9@80ccw
for m in netaif pd; do
python scripts/experiment1/reliability.py --backend mujoco --iterations 3000 --set env.task=full --first-seed 100000 --label survey_$m --method $m --batch-envs 1152 --stage full09=$CELLS:64 --out runs/i40/survey
done
