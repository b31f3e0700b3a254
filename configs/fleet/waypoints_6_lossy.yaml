# Six default (Otter-class) boats on a waypoint survey line over a lossy radio: 30 % of the
# state messages lost, 150 ± 50 ms latency. The mission defaults: the lattice law
# (docs/formation-safety.md), course control, remembered boats.
#   .venv/bin/fleetctl check   configs/fleet/waypoints_6_lossy.yaml
#   .venv/bin/fleetctl mission configs/fleet/waypoints_6_lossy.yaml --speedup 2
name: waypoints-6-lossy
home: {lat: 44.4056, lon: 8.9463}
duration_s: 200
seed: 21
fleet:
  count: 6
  start: {kind: random, center_m: [0, 0], radius_m: 18, heading_deg: 90}
path:
  kind: waypoints
  points_m: [[0, 0], [0, 60], [40, 100], [40, 150]]
  turn_radius_m: 25
network: {dropout: 0.3, latency_ms: 150, jitter_ms: 50}
