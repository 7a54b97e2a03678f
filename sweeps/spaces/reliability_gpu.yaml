# Issue 15's reliability sweep: converged share first, then p95 error, over 288 envs per
# configuration (12 seeds x 8 envs per shape), on seeds 100000+ (reports use seeds from 0).
# The space widens turn_gpu.yaml toward what the failure classes point at: gentler output
# gains (down to 0.1; violent commands break the grasp), the essential test's floor and
# patience (steady-state redraws that throw away a converged configuration), and the
# control law's position gain.
#   netaif sweep sweeps/spaces/reliability_gpu.yaml --strategy random --trials 128 --batch-trials 768
base:
  env.shape: mixed
  envs: 24
  iterations: 2000
  chunk: 500
  trace_every: 0
  network.strides: [7]
seeds: 12
first_seed: 100000
objective:
  metric: reliability
network.hidden_widths:
  choice: [[7], [14], [21]]
network.feedback:
  choice: [false, true]
network.threshold:
  loguniform: [0.1, 10.0]
network.weight_scale:
  loguniform: [0.25, 4.0]
network.output_gain:
  loguniform: [0.1, 20.0]
network.test_interval:
  int: [0, 20]
network.essential_interval:
  int: [5, 80]
network.essential_shrink:
  uniform: [0.0, 0.3]
network.essential_floor:
  loguniform: [0.002, 0.1]
network.essential_patience:
  int: [1, 4]
control_law.angle_gain:
  loguniform: [0.3, 3.0]
control_law.position_gain:
  loguniform: [0.3, 3.0]
network.essential_growth:
  choice: [0.0, 0.1, 0.3, 1.0]
