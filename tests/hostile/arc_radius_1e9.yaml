# expect: path.radius_m
name: hostile
duration_s: 20
fleet: 
  count: 2
  start: {kind: parallel, center_m: [0, 0], spacing_m: 8}
path: {kind: arc, center_m: [0, 0], radius_m: 1.0e+9, sweep_deg: 90}
