# expect: path.x[1]
name: hostile
duration_s: 20
fleet: 
  count: 2
  start: {kind: parallel, center_m: [0, 0], spacing_m: 8}
path: {kind: polynomial, x: [0, .inf], y: [0, 60]}
