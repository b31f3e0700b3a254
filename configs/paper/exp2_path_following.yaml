# Paper experiment 2 (Figs 7–8): swarm aggregation combined with path following of the
# centroid along a quasi-sinusoidal 6th-order polynomial path spanning about 60 m East.
name: paper-exp2-path-following
home: {lat: 44.4056, lon: 8.9463}      # Genoa harbour (CNR-ISSIA), origin of local NED
duration_s: 120                         # upper bound; the mission ends when the path is done
seed: 7
fleet:
  count: 4
  start: {kind: random, center_m: [0, 0], radius_m: 15, heading_deg: 90}
swarm: {law: paper, alpha: 1.0, beta: 2.0, eta_m: 3.0, k_mps: 0.5, inner: barrier, range_m: null}
guidance: {speed_mps: 1.0, k_rho: 1.0, k_nu: 0.3, approach_angle_deg: 60, rate_hz: 10, course_control: false}
path:
  # x(τ) = 8 sin(2πτ) fitted by least squares with x(0) = x(1) = 0, y(τ) = 60 τ, τ ∈ [0, 1]:
  # length 69.5 m, max curvature 0.090 1/m (radius 11.1 m) — see docs/reproduction.md
  kind: polynomial
  x: [0.0, 45.839, 75.09, -758.753, 1063.039, -425.216, 0.001]
  y: [0.0, 60.0]
vehicle:
  speed_over_ground: false             # the paper's eq. 3: the loop holds speed through the water (Rover: over ground)
  # The paper simulates its boats as closed-loop linear transfer functions (§IX) without giving
  # their poles. Figs 5–6 settle only when those loops are fast compared with the swarm law's
  # stiffness near equilibrium (≈ 4 1/s): 12 rad/s here. configs/otter/ flies the same
  # experiments with the Otter-class dynamic boat, where the formation keeps a limit cycle
  # (docs/reproduction.md).
  model: transfer_function
  heading_loop_pole_rps: 12.0
  speed_loop_sigma_ps: 12.0
  speed_loop_omega_n_rps: 0.0
disturbance: {speed_sigma_mps: 0.0, heading_sigma_rad: 0.0}
