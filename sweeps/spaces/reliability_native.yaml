# Issue 24's reliability search, on the native backend (a CPU is enough): every configuration
# runs the whole Table 4 grid (default physics, then cases A, B and C at deviation 0.75) on
# 264 envs per cell (11 seeds x 8 envs per shape), on tuning seeds 100000+ (reports use 0+),
# and the reliability objective pools all 1,056: converged share first, then the p95 error.
#
# The space is what the failure classes of the native Table 4 grid point at
# (docs/reliability/README.md): a grasp lost while turning, when a redrawn channel drives an
# arm joint the wrong way and its error may grow by 30% before the growth test throws the
# draw out (essential_growth); and the last fraction of a degree, where the wrist channel's
# error (0.77 x angle error) drops under essential_floor and is never tested again.
#   netaif sweep sweeps/spaces/reliability_native.yaml --backend mujoco --batch-trials 99 --out runs/rel_native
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
  - {env.case: A, env.deviation: 0.75}
  - {env.case: B, env.deviation: 0.75}
  - {env.case: C, env.deviation: 0.75}
objective:
  metric: reliability
network.essential_growth: [0.02, 0.03, 0.05]
network.essential_floor: [0.003, 0.006, 0.01]
