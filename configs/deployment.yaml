# The fleet of docs/deployment.md: 4 boats across computers, short enough to fly at 1× in
# well under a minute (tests/test_docs_run.py flies the doc's commands with it, as written).
name: deployment
home: {lat: 44.4056, lon: 8.9463}      # Genoa harbour (CNR-ISSIA), origin of local NED
duration_s: 45                          # upper bound; the mission ends when the path is done
seed: 3
fleet:
  count: 4
  start: {kind: random, center_m: [0, 0], radius_m: 12, heading_deg: 90}
path: {kind: line, start_m: [0, 0], end_m: [0, 20]}
