set -x
cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
S1=A:0.9@20cw,A:0.9@45cw,A:0.9@80cw,A:0.9@20ccw,A:0.9@45ccw,A:0.9@80ccw,B:0.9@20cw,B:0.9@45cw,B:0.9@80cw,B:0.9@20ccw,B:0.9@45ccw,B:0.9@80ccw,C:0.9@20cw,C:0.9@45cw,C:0.9@80cw,C:0.9@20ccw,C:0.9@45ccw,C:0.9@80ccw
for p in 3 5 10; do
python scripts/experiment1/reliability.py --backend mujoco --iterations 3000 --set env.task=full --set network.essential_patience=$p --first-seed 100000 --label patience$p --batch-envs 1152 --stage full09=$S1:64 --stage fulldefault=default:128 --out runs/i40/search
python scripts/experiment1/reliability.py --backend mujoco --iterations 2000 --set network.essential_patience=$p --first-seed 100000 --label patience$p --batch-envs 1536 --stage table4=default,A:0.75,B:0.75,C:0.75:128 --stage dev09=A:0.9,B:0.9,C:0.9:64 --stage targets=default@10cw,default@10ccw,default@30cw,default@45ccw,default@60ccw,default@75cw,default@90cw,default@90ccw:64 --out runs/i40/search
done
