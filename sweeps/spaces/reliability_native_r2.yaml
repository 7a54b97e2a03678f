# Issue 24's second reliability search (native backend, tuning seeds 100000+), after the first
# round's defaults (essential_growth 0.02, floor 0.003) lost 1.4-2.7% of grasps at 90 deg targets
# and stalled 7% of circles at case C 0.9 on the evaluation seeds. Traces of 90 deg runs on
# tuning seeds (scripts/experiment1/trace_netaif.py) showed why: the interval test's relative bound asks a
# 1.2 rad wrist error for 0.06 of progress per 20 iterations, 63% of full speed, so working
# configurations are redrawn through the whole turn, and each redraw may turn the wrist the
# wrong way while the grip trails. The new option essential_shrink_max caps that demand.
# Cells: the default case at 45 deg and at the far targets, a near target, and every case at 0.9.
#   netaif sweep sweeps/spaces/reliability_native_r2.yaml --backend mujoco --batch-trials 44 --out runs/rel_native_r2
base:
  env.shape: mixed
  envs: 24
  iterations: 2000
  chunk: 500
  trace_every: 0
seeds: 11
first_seed: 100000
cells:
  - {env.case: default}
  - {env.case: default, env.target_deg: 90.0}
  - {env.case: default, env.target_deg: 90.0, env.direction: counterclockwise}
  - {env.case: default, env.target_deg: 10.0, env.direction: counterclockwise}
  - {env.case: A, env.deviation: 0.9}
  - {env.case: B, env.deviation: 0.9}
  - {env.case: C, env.deviation: 0.9}
objective:
  metric: reliability
network.essential_shrink_max: [0.0, 0.01, 0.02, 0.03]
