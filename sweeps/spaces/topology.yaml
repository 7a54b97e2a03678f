# Topology and reset options around the per-channel-block default (GPU-sized).
base:
  env.shape: mixed
  envs: 24
  iterations: 2000
  network.padded_hidden: 56
  network.strides: [7]
seeds: 8
network.hidden_widths:
  choice: [[7], [14], [28], [14, 14], [28, 28]]
network.feedback:
  choice: [true, false]
network.threshold:
  loguniform: [0.1, 4.0]
network.output_gain:
  loguniform: [2.0, 40.0]
network.essential_interval:
  int: [10, 100]
network.essential_shrink:
  uniform: [0.0, 0.3]
network.weight_distribution:
  choice: [uniform, gaussian, uniselector]
control_law.angle_gain:
  loguniform: [0.3, 3.0]
