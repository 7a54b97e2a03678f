# The evaluation as it ran (2026-12-18): eval.sh ran its first command only (trained_frozen paper),
# evalB.sh its first (trained_frozen table4); evalC.sh ran the rest; s2s.sh the sim-to-sim rows.
# The scripts were re-ordered mid-session for this 2-core machine's time; each stage ran once.
#!/usr/bin/env bash
# Issue 37's evaluation on seeds 0+ (networks trained on 100000+), native, 256 per shape and row.
source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
T=runs/t37/train_100000
O=runs/t37/eval
python scripts/experiment1/reliability.py --label trained_frozen --first-seed 0 --stage "paper=$ROWS,default:256" --set init.path=$T --set init.mode=frozen --out $O
python scripts/experiment1/reliability.py --label pd --method pd --first-seed 0 --stage "paper=$ROWS,default:256" --out $O
python scripts/experiment1/reliability.py --label trained_adaptive --first-seed 0 --stage "paper=$ROWS,default:256" --set init.path=$T --set init.mode=adaptive --out $O
python scripts/experiment1/reliability.py --label online --first-seed 0 --stage "paper=$ROWS,default:256" --out $O
python scripts/experiment1/reliability.py --label trained_frozen --first-seed 0 --stage "table4=default,A:0.75,B:0.75,C:0.75:1024" --stage "targets=default@10cw,default@30cw,default@60cw,default@90cw,default@10ccw,default@30ccw,default@60ccw,default@90ccw:512" --set init.path=$T --set init.mode=frozen --out $O
#!/usr/bin/env bash
# Issue 37's evaluation, re-ordered for this session's CPU (after trained_frozen paper): eval seeds 0+.
source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
T=runs/t37/train_100000
O=runs/t37/eval
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
CROWS="location_noise_C=0.1,orientation_noise_C=20,location_noise_C=0.0001"
LAW="--set control_law.grasp_position_trust=1 --set control_law.grasp_axis_trust=1"
python scripts/experiment1/reliability.py --label trained_frozen --first-seed 0 --stage "table4=default,A:0.75,B:0.75,C:0.75:1024" --set init.path=$T --out $O
python scripts/experiment1/reliability.py --label pd --method pd --first-seed 0 --stage "paper=$ROWS,default:256" --out $O
python scripts/experiment1/reliability.py --label trained_frozen_lawC --first-seed 0 --stage "paperC=$CROWS:256" --set init.path=$T $LAW --out $O
python scripts/experiment1/reliability.py --label pd_lawC --method pd --first-seed 0 --stage "paperC=$CROWS:256" $LAW --out $O
python scripts/experiment3/plant_change.py --init-from $T --modes frozen adaptive --online --change case=B:0.75 --change case=C:0.9 \
  --change target=80cw --change case=B:0.9+target=30ccw --envs 192 --seed 0 --out docs/robustness/experiment3/plant_change
python scripts/experiment1/reliability.py --label trained_adaptive --first-seed 0 --stage "paper=$ROWS,default:128" --set init.path=$T --set init.mode=adaptive --out $O
for s in 0 1 2; do
  python scripts/experiment1/reliability.py --label ppo_seed$s --method rl --run-dir docs/baselines/experiment2/ppo/seed_$s --first-seed 0 --stage "paper=$ROWS,default:32" --out $O
done
python scripts/experiment1/reliability.py --label trained_frozen --first-seed 0 --stage "targets=default@10cw,default@30cw,default@60cw,default@90cw,default@10ccw,default@30ccw,default@60ccw,default@90ccw:512" --set init.path=$T --out $O
M="location_circle=0.01,location_circle=0.02,location_circle=0.035,orientation_circle=5,orientation_circle=10,location_walk=0.02,location_walk=0.05,location_walk=0.1"
python scripts/experiment1/reliability.py --label trained_frozen --first-seed 0 --stage "motion=$M:64" --set init.path=$T --out $O
python scripts/experiment1/reliability.py --label pd --method pd --first-seed 0 --stage "motion=$M:64" --out $O
#!/usr/bin/env bash
# The rest of issue 37's evaluation (after trained_frozen table4): eval seeds 0+.
source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
T=runs/t37/train_100000
O=runs/t37/eval
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
CROWS="location_noise_C=0.1,orientation_noise_C=20,location_noise_C=0.0001"
LAW="--set control_law.grasp_position_trust=1 --set control_law.grasp_axis_trust=1"
TARGETS="default@10cw,default@30cw,default@60cw,default@90cw,default@10ccw,default@30ccw,default@60ccw,default@90ccw"
python scripts/experiment1/reliability.py --label pd --method pd --first-seed 0 --stage "paper=$ROWS,default:256" --out $O
python scripts/experiment1/reliability.py --label trained_frozen_lawC --first-seed 0 --stage "paperC=$CROWS:256" --set init.path=$T $LAW --out $O
python scripts/experiment1/reliability.py --label pd_lawC --method pd --first-seed 0 --stage "paperC=$CROWS:256" $LAW --out $O
python scripts/experiment3/plant_change.py --init-from $T --modes frozen adaptive --online --change case=B:0.75 --change case=C:0.9 \
  --change target=80cw --change case=B:0.9+target=30ccw --envs 384 --seed 0 --out docs/robustness/experiment3/plant_change
# The default case has no per-env randomness: under best_per_shape every env of a shape is the same
# episode (512 copies per shape), so the population of trained networks
# (own_index: 1,024 different networks per shape) at 128 per shape beside it.
python scripts/experiment1/reliability.py --label trained_frozen --first-seed 0 --stage "targets=$TARGETS:512" --set init.path=$T --out $O
python scripts/experiment1/reliability.py --label trained_frozen_own_index --first-seed 0 --stage "targets=$TARGETS:128" --set init.path=$T --set init.assignment=own_index --out $O
python scripts/experiment1/reliability.py --label trained_adaptive --first-seed 0 --stage "paper=$ROWS,default:256" --set init.path=$T --set init.mode=adaptive --out $O
for s in 0 1 2; do
  python scripts/experiment1/reliability.py --label ppo_seed$s --method rl --run-dir docs/baselines/experiment2/ppo/seed_$s --first-seed 0 --stage "paper=$ROWS,default:64" --out $O
done
M="location_circle=0.01,location_circle=0.02,location_circle=0.035,orientation_circle=5,orientation_circle=10,location_walk=0.02,location_walk=0.05,location_walk=0.1"
python scripts/experiment1/reliability.py --label trained_frozen --first-seed 0 --stage "motion=$M:128" --set init.path=$T --out $O
python scripts/experiment1/reliability.py --label pd --method pd --first-seed 0 --stage "motion=$M:128" --out $O
python scripts/experiment1/reliability.py --label online --first-seed 0 --stage "paper=$ROWS,default:256" --out $O
#!/usr/bin/env bash
source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
O=docs/robustness/experiment3/sim_to_sim
python scripts/experiment3/sim_to_sim.py --trained runs/t37/train_100000 --episodes 16 --out $O \
  --rows "location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,orientation_noise_A=2,orientation_noise_B=5"
python scripts/experiment3/sim_to_sim.py --trained runs/t37/train_100000 --episodes 16 --out $O --tag _lawC \
  --law-set grasp_position_trust=1 --law-set grasp_axis_trust=1 --rows "location_noise_C=0.1,orientation_noise_C=20"
