# The GPU sweep of issue 5: 256 random configurations x 8 seeds x 3 handle shapes on `turn`
# (one env per shape per trial), all in one static group (numbers and topology vary, the
# categorical options stay at their defaults), so the whole sweep is 2 compiled programs.
#   netaif sweep sweeps/spaces/turn_gpu.yaml --strategy random --trials 256 --batch-trials 2048
base:
  env.shape: mixed
  envs: 3
  iterations: 2000
  chunk: 500
  network.strides: [7]
seeds: 8
objective:
  metric: final_error_median_deg
network.hidden_widths:
  choice: [[7], [14], [21], [7, 7], [14, 14]]
network.feedback:
  choice: [false, true]
network.threshold:
  loguniform: [0.1, 4.0]
network.weight_scale:
  loguniform: [0.25, 4.0]
network.output_gain:
  loguniform: [2.0, 40.0]
network.test_interval:
  int: [0, 20]
network.essential_interval:
  int: [10, 100]
network.essential_shrink:
  uniform: [0.0, 0.3]
control_law.angle_gain:
  loguniform: [0.3, 3.0]
