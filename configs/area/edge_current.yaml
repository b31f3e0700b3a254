# A path along the operating area's edge with a current towards it and noise: the Monte Carlo of
# docs/operating-area.md (bench/area_montecarlo.py). The line runs 150 m East, 17 m South of the
# keep-in's North edge: margin 3 m + the 5-boat formation's footprint 13.39 m + 0.6 m to spare
# (`fleetctl check` prints it). A pier (keep_out) lies 25 m South of the line.
name: area-edge-current
home: {lat: 44.4056, lon: 8.9463}
duration_s: 260
seed: 3
fleet:
  count: 5
  start: {kind: random, center_m: [-12, -25], radius_m: 14, heading_deg: 90}
path:
  kind: waypoints
  points_deg: [[44.4056000, 8.9463000], [44.4056000, 8.9481831]]
area:
  keep_in: [[44.4050600, 8.9455468], [44.4057530, 8.9455468], [44.4057530, 8.9488107], [44.4050600, 8.9488107]]
  keep_out: [[[44.4052400, 8.9470532], [44.4053750, 8.9470532], [44.4053750, 8.9473043], [44.4052400, 8.9473043]]]
  margin_m: 3
disturbance:
  speed_sigma_mps: 0.05
  heading_sigma_rad: 0.03
  position_sigma_m: 0.05
  noise_period_s: 0.1
  current: {speed_mps: 0.3, direction_deg: 0}   # towards North: towards the edge
