# expect: fleet.start.positions_m[1]
name: hostile
duration_s: 20
fleet: 
  count: 2
  start: {kind: explicit, positions_m: [[0, 0], [5, 0]]}
path: {kind: line, start_m: [0, 0], end_m: [30, 0]}
