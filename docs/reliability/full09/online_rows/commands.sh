cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
while pgrep -f "eval_netaif.sh" > /dev/null; do sleep 5; done
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
for p in 1 5; do
python scripts/experiment1/reliability.py --label online_patience$p --first-seed 0 --set network.essential_patience=$p --stage "paper=$ROWS,default:64" --out runs/i40/online_rows
done
