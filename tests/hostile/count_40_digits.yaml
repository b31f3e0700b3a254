# expect: fleet.count
name: hostile
duration_s: 20
fleet: 
  count: 1111111111111111111111111111111111111111
path: {kind: line, start_m: [0, 0], end_m: [30, 0]}
