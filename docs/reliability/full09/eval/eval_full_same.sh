cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
while pgrep -f "eval_netaif.sh" > /dev/null; do sleep 5; done
# The README's own full-task command (the same seeds as its earlier 1,535 of 1,536), new defaults.
python scripts/experiment1/reliability.py --backend mujoco --iterations 3000 --set env.task=full --label patience5_same_seeds --stage full=default:512 --out runs/i40/eval
