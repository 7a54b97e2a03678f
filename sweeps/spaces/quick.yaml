# A CPU-sized sweep: 8 configurations x 1 seed on the mixed-shape turn task.
base:
  env.shape: mixed
  envs: 3
  iterations: 400
  chunk: 200
seeds: 1
network.output_gain: [5.0, 10.0]
network.essential_interval: [20, 40]
network.signal_rule: [carried, presynaptic]
