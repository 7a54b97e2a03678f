set -x
cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
T=docs/robustness/experiment3/trained_seed100000
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
python scripts/experiment1/reliability.py --label c1_validated --first-seed 200000 --stage "r8=$ROWS,default,location_walk=0.05,location_walk=0.1,location_walk=0.15:64" --set init.path=$T --set "init.networks=[1719,454,848]" --out runs/t37/r8
python scripts/experiment1/reliability.py --label c0_best_per_shape --first-seed 200000 --stage "r8=$ROWS,default,location_walk=0.05,location_walk=0.1,location_walk=0.15:64" --set init.path=$T --out runs/t37/r8
