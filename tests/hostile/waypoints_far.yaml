# expect: path.points_m
name: hostile
duration_s: 20
fleet: 
  count: 2
  start: {kind: parallel, center_m: [0, 0], spacing_m: 8}
path: {kind: waypoints, points_m: [[0, 0], [0, 5.0e+6]]}
