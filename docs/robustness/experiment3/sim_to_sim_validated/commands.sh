set -x
cd /work/main; source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
T=docs/robustness/experiment3/trained_seed100000
O=docs/robustness/experiment3/sim_to_sim_validated
python scripts/experiment3/sim_to_sim.py --trained $T --networks 1719,454,848 --episodes 16 --out $O --rows orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,orientation_noise_A=2,orientation_noise_B=5,location_walk=0.1
python scripts/experiment3/sim_to_sim.py --trained $T --networks 1719,454,848 --episodes 16 --out $O --tag _lawC --law-set grasp_position_trust=1 --law-set grasp_axis_trust=1 --rows location_noise_C=0.1,orientation_noise_C=20
