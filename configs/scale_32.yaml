# Scale: 32 boats flown at 1x real time on one machine (docs/benchmarks.md, "Scale and latency").
# About 60 s of emulated time (the path is done at ≈ 57 s) along a straight line East; each boat sees only the boats within
# swarm.range_m (the paper's visibility R), so the formation is a lattice, not one clump.
#   fleetctl mission configs/scale_32.yaml      (= --boats-per-process 8: above 16 boats, auto puts the fleet in 4 groups)
# (1x by default; above 16 agent processes the agents are Zenoh clients of the supervisor's router)
name: scale-32
home: {lat: 44.4056, lon: 8.9463}
duration_s: 60
seed: 11
fleet:
  count: 32
  start: {kind: random, center_m: [0, 0], radius_m: 40, heading_deg: 90}
swarm: {law: paper, alpha: 1.0, beta: 2.0, eta_m: 3.0, k_mps: 0.5, inner: barrier, range_m: 10.0}
guidance: {speed_mps: 1.0, k_rho: 1.0, k_nu: 0.3, approach_angle_deg: 60, rate_hz: 10, course_control: false}
path: {kind: line, start_m: [0, 0], end_m: [0, 57]}
vehicle:
  model: transfer_function
  heading_loop_pole_rps: 12.0
  speed_loop_sigma_ps: 12.0
  speed_loop_omega_n_rps: 0.0
disturbance: {speed_sigma_mps: 0.0, heading_sigma_rad: 0.0}
