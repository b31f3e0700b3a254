# The paper's experiment with an Otter-class boat (eq. 3 plant, loops of eqs 4-7 at the
# defaults of docs/conventions.md) instead of the paper's fast transfer functions: see docs/reproduction.md.
# Paper experiment 2 (Figs 7–8): swarm aggregation combined with path following of the
# centroid along a quasi-sinusoidal 6th-order polynomial path spanning about 60 m East.
name: otter-exp2-path-following
home: {lat: 44.4056, lon: 8.9463}      # Genoa harbour (CNR-ISSIA), origin of local NED
duration_s: 120                         # upper bound; the mission ends when the path is done
seed: 7
fleet:
  count: 4
  start: {kind: random, center_m: [0, 0], radius_m: 15, heading_deg: 90}
swarm: {law: paper, alpha: 1.0, beta: 2.0, eta_m: 3.0, k_mps: 0.5, inner: barrier, range_m: null}
vehicle: {model: dynamic}
guidance: {speed_mps: 1.0, k_rho: 1.0, k_nu: 0.3, approach_angle_deg: 60, rate_hz: 10, course_control: false}
path:
  # x(τ) = 8 sin(2πτ) fitted by least squares with x(0) = x(1) = 0, y(τ) = 60 τ, τ ∈ [0, 1]:
  # length 69.5 m, max curvature 0.090 1/m (radius 11.1 m) — see docs/reproduction.md
  kind: polynomial
  x: [0.0, 45.839, 75.09, -758.753, 1063.039, -425.216, 0.001]
  y: [0.0, 60.0]
disturbance: {speed_sigma_mps: 0.0, heading_sigma_rad: 0.0}
