# expect: fleet.start.spacing_m
name: hostile
duration_s: 20
fleet: 
  count: 3
  start: {kind: parallel, spacing_m: 2}
path: {kind: line, start_m: [0, 0], end_m: [30, 0]}
