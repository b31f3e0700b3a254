# expect: duration_s
name: hostile
duration_s: 86400
fleet: 
  count: 2
  start: {kind: parallel, center_m: [0, 0], spacing_m: 8}
path: {kind: course, course_deg: 90}
guidance: {speed_mps: 20}
swarm: {k_mps: 0.5}
