# Paper Table I (§IX-A): Monte Carlo of collisions against the sea state σd, inner model `barrier`.
#   fleetctl montecarlo configs/paper/table1_barrier.yaml --out runs/table1-barrier
# Every run flies experiment 2 (same path, fleet, laws and boat as configs/paper/exp2_path_following.yaml)
# with, per run, a sea current of direction U[0, 90°] and intensity |N(0, σd)| and, every
# disturbance.noise_period_s, a position perturbation N(0, σd) on each axis of every boat.
# `fleetctl montecarlo` sets the current and σd per run (--sigmas); the values below are cleared.
# Choices the paper leaves open, and why: docs/reproduction.md "Table I".
name: paper-table1-barrier
home: {lat: 44.4056, lon: 8.9463}      # Genoa harbour (CNR-ISSIA), origin of local NED
duration_s: 120                         # run length bound: a run ends when its fleet has done the path (≈ 65 s)
seed: 7                                 # every run's seed derives from (seed, σd, run index)
fleet:
  count: 4
  start: {kind: random, center_m: [0, 0], radius_m: 15, heading_deg: 90}
swarm:
  # `barrier`: gr = β / max(d − 2η, ε_r) plus gca: repulsive for every d > 0, a pair pushed inside is pushed out
  {law: paper, alpha: 1.0, beta: 2.0, eta_m: 3.0, k_mps: 0.5, inner: barrier, epsilon_r_m: 0.05, range_m: null}
guidance: {speed_mps: 1.0, k_rho: 1.0, k_nu: 0.3, approach_angle_deg: 60, rate_hz: 10, course_control: false}
path:
  # experiment 2's quasi-sinusoid: x(τ) = 8 sin(2πτ) fitted by a 6th-order polynomial, y(τ) = 60 τ;
  # length 69.5 m, max curvature 0.090 1/m
  kind: polynomial
  x: [0.0, 45.839, 75.09, -758.753, 1063.039, -425.216, 0.001]
  y: [0.0, 60.0]
vehicle:
  speed_over_ground: false             # the paper's eq. 3: the loop holds speed through the water (Rover: over ground)
  # the paper's closed loops as transfer functions, fast (12 rad/s), as in configs/paper/exp2;
  # physics_dt_s stays 0.02 s: at 0.05 s these loops are under-resolved (p·dt = 0.6) and the
  # formation collides with no disturbance at all (docs/reproduction.md)
  model: transfer_function
  heading_loop_pole_rps: 12.0
  speed_loop_sigma_ps: 12.0
  speed_loop_omega_n_rps: 0.0
  physics_dt_s: 0.02
disturbance:
  speed_sigma_mps: 0.0                  # Table I perturbs positions only (no speed/heading noise)
  heading_sigma_rad: 0.0
  position_sigma_m: 0.0                 # set per run from --sigmas
  noise_period_s: 0.5                   # one position draw every 0.5 s (docs/reproduction.md: why, and the sensitivity)
  current: {speed_mps: 0.0, direction_deg: 0}   # drawn per run
