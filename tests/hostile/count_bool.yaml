# expect: fleet.count
name: hostile
duration_s: 20
fleet: 
  count: true
path: {kind: line, start_m: [0, 0], end_m: [30, 0]}
