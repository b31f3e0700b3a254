# A mixed fleet: five boats, two models. Boats 1-3 the default (Otter-class) boat; boats 4 and 5
# a slower-steering boat with its own loops (heading pole 0.9 rad/s, speed loop omega_n 0.35
# rad/s, as `fleetctl identify` would write them) and a wider speed band.
#   .venv/bin/fleetctl check      configs/fleet/mixed_5.yaml
#   .venv/bin/fleetctl simulate   configs/fleet/mixed_5.yaml
#   .venv/bin/fleetctl montecarlo configs/fleet/mixed_5.yaml --runs 200 --sigmas 0.1
#   .venv/bin/fleetctl mission    configs/fleet/mixed_5.yaml --speedup 5
name: mixed-5
home: {lat: 44.4056, lon: 8.9463}
duration_s: 60
seed: 25
fleet:
  count: 5
  start: {kind: random, center_m: [0, 0], radius_m: 18, min_separation_m: 8, heading_deg: 90}  # d_eq apart
path: {kind: line, start_m: [0, 0], end_m: [0, 40]}
vehicles:
  - id: 4
    boat: {heading_loop_pole_rps: 0.9, speed_loop_omega_n_rps: 0.35, max_speed_mps: 1.6, min_speed_mps: 0.4}
  - id: 5
    boat: {heading_loop_pole_rps: 0.9, speed_loop_omega_n_rps: 0.35, max_speed_mps: 1.6, min_speed_mps: 0.4}
