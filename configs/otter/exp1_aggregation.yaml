# The paper's experiment with an Otter-class boat (eq. 3 plant, loops of eqs 4-7 at the
# defaults of docs/conventions.md) instead of the paper's fast transfer functions: see docs/reproduction.md.
# Paper experiment 1 (Figs 5–6): pure swarm aggregation. Four boats start at rest at random
# places; ug is a constant 1 m/s at course 90° (East), no path following.
name: otter-exp1-aggregation
home: {lat: 44.4056, lon: 8.9463}
duration_s: 60
seed: 3
fleet:
  count: 4
  start: {kind: random, center_m: [0, 0], radius_m: 15, heading_deg: 90}
swarm: {law: paper, alpha: 1.0, beta: 2.0, eta_m: 3.0, k_mps: 0.5, inner: barrier}
vehicle: {model: dynamic}
guidance: {speed_mps: 1.0, course_control: false}
path: {kind: course, course_deg: 90}
