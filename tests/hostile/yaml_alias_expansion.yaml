# expect: -
name: hostile
duration_s: 20
fleet: 
  count: 2
  start: {kind: parallel, center_m: [0, 0], spacing_m: 8}
path: {kind: line, start_m: [0, 0], end_m: [30, 0]}
b0: &b0 [x, x, x, x, x, x, x, x]
b1: &b1 [*b0, *b0, *b0, *b0, *b0, *b0, *b0, *b0]
b2: &b2 [*b1, *b1, *b1, *b1, *b1, *b1, *b1, *b1]
b3: &b3 [*b2, *b2, *b2, *b2, *b2, *b2, *b2, *b2]
b4: &b4 [*b3, *b3, *b3, *b3, *b3, *b3, *b3, *b3]
b5: &b5 [*b4, *b4, *b4, *b4, *b4, *b4, *b4, *b4]
b6: &b6 [*b5, *b5, *b5, *b5, *b5, *b5, *b5, *b5]
b7: &b7 [*b6, *b6, *b6, *b6, *b6, *b6, *b6, *b6]
