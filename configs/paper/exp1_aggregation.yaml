# Paper experiment 1 (Figs 5–6): pure swarm aggregation. Four boats start at rest at random
# places; ug is a constant 1 m/s at course 90° (East), no path following.
name: paper-exp1-aggregation
home: {lat: 44.4056, lon: 8.9463}
duration_s: 60
seed: 3
fleet:
  count: 4
  start: {kind: random, center_m: [0, 0], radius_m: 15, heading_deg: 90}
swarm: {law: paper, alpha: 1.0, beta: 2.0, eta_m: 3.0, k_mps: 0.5, inner: barrier}
guidance: {speed_mps: 1.0, course_control: false}
path: {kind: course, course_deg: 90}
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
