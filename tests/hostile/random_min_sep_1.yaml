# expect: fleet.start.min_separation_m
name: hostile
duration_s: 20
fleet: 
  count: 3
  start: {kind: random, radius_m: 20, min_separation_m: 1}
path: {kind: line, start_m: [0, 0], end_m: [30, 0]}
