# Issue 31's screen: the noise-aware essential test (network.essential_smoothing,
# network.essential_noise_margin) on the undisturbed Table 4 grid and the paper's ten
# disturbance rows at once, on tuning seeds 100000+. The rule that reads the results is in
# docs/robustness/README.md (scripts/experiment3/robustness_choose.py applies it).
#   netaif sweep sweeps/spaces/robustness_native.yaml --strategy grid --batch-trials 36 --out runs/robust-screen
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
network.essential_smoothing: [0.0, 0.8, 0.95]
network.essential_noise_margin: [0.0, 3.0, 5.0]
