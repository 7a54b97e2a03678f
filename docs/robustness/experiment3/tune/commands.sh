#!/usr/bin/env bash
# Issue 37's protocol-default candidates on tuning seeds 200000+ (docs/robustness/README.md).
source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
for c in frozen:own_index frozen:best_per_shape adaptive:own_index; do
  m=${c%%:*}; a=${c#*:}
  python scripts/experiment1/reliability.py --label "trained_${m}_${a}" --first-seed 200000 --stage "tune=$ROWS,default:64" \
    --set init.path=runs/t37/train_100000 --set init.mode=$m --set init.assignment=$a --out runs/t37/tune
done
#!/usr/bin/env bash
source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
ROWS="location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,orientation_noise_B=5,orientation_noise_C=20"
for c in 0.03:3 0.1:3 0.03:10; do
  f=${c%%:*}; p=${c#*:}
  python scripts/experiment1/reliability.py --label "adaptive_floor${f}_patience${p}" --first-seed 200000 --stage "tune=$ROWS,default:64" \
    --set init.path=runs/t37/train_100000 --set init.mode=adaptive --set init.assignment=best_per_shape \
    --set init.adaptive_floor=$f --set init.adaptive_patience=$p --out runs/t37/tune
done
#!/usr/bin/env bash
source /work/venv/bin/activate; export NETAIF_JAX_CACHE=$HOME/.cache/netaif_jax/xla
ROWS="location_noise_C=0.1,orientation_noise_C=20,location_noise_C=0.0001"
for c in 0:0 1:1 1:0 0.9:0.9; do
  p=${c%%:*}; a=${c#*:}
  python scripts/experiment1/reliability.py --label "lawC_trust${p}_${a}" --first-seed 200000 --stage "tuneC=$ROWS:64" \
    --set init.path=runs/t37/train_100000 --set control_law.grasp_position_trust=$p --set control_law.grasp_axis_trust=$a \
    --out runs/t37/tune
done
