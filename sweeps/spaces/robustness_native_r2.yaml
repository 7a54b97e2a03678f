# Issue 31, round 2 of the screen (docs/robustness/README.md): do the kept networks amplify
# sensor noise? The motor command's bound and gain, crossed with the noise-aware essential
# test; the same 14 cells and tuning seeds as robustness_native.yaml.
#   netaif sweep sweeps/spaces/robustness_native_r2.yaml --strategy grid --batch-trials 48 --out runs/robust-screen-r2
base:
  env.shape: mixed
  envs: 6
  iterations: 2000
  chunk: 500
  trace_every: 0
seeds: 4
first_seed: 100000
objective:
  metric: accuracy_pct
cells:
  - {}
  - {env.case: A, env.deviation: 0.75}
  - {env.case: B, env.deviation: 0.75}
  - {env.case: C, env.deviation: 0.75}
  - {env.disturbance.location_circle_amplitude_m: 0.05}
  - {env.disturbance.orientation_circle_amplitude_deg: 20.0}
  - {env.disturbance.location_walk_speed_m_s: 0.2}
  - {env.disturbance.orientation_walk_speed_deg_s: 20.0}
  - {env.disturbance.location_noise_m: 0.005}
  - {env.disturbance.location_noise_m: 0.01, env.filter.kind: kalman}
  - {env.disturbance.location_noise_m: 0.1, env.filter.kind: kalman+lowpass}
  - {env.disturbance.orientation_noise_deg: 2.0}
  - {env.disturbance.orientation_noise_deg: 5.0, env.filter.kind: kalman}
  - {env.disturbance.orientation_noise_deg: 20.0, env.filter.kind: kalman+lowpass}
network.command_limit: [1.0, 0.5, 0.25]
network.output_gain: [3.123661707029161, 1.0]
network.essential_smoothing: [0.0, 0.8]
network.essential_noise_margin: [0.0, 5.0]
