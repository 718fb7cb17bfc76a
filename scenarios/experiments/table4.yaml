# The paper's Table IV: hops from each generator bus to each fault bus (BFS on the intact
# network) and the IIWFedAvg weight budget of G2..G10 by distance zone. Both come from each
# run's metrics.json (hops, weight_zones_percent); the runs are 1 s long because nothing
# here depends on the dynamics.
experiment: table4
description: Topological distance (hops) from each generator to each fault bus, and the weight zones (paper Table IV)
base:
  plant: {horizon: 1.0, metrics_window: 1.0}
  deployment: {default: dpfl}
variants:
  fault:
    F1: {grid: {fault: F1}}
    F2: {grid: {fault: F2}}
    F3: {grid: {fault: F3}}
    F4: {grid: {fault: F4}}
    F5: {grid: {fault: F5}}
tables:
  - title: Hops from each generator to each fault bus, sorted by proximity to F3
    rows: [G6, G7, G4, G5, G3, G8, G9, G10, G2]
    columns: fault
    value: generators.{row}.hops
    digits: 0
    paper:
      G6: [4, 8, 1, 7, 7]
      G7: [4, 8, 2, 7, 7]
      G4: [3, 7, 4, 6, 6]
      G5: [4, 8, 5, 7, 7]
      G3: [6, 2, 7, 9, 4]
      G8: [4, 7, 7, 3, 5]
      G9: [4, 9, 7, 1, 7]
      G10: [4, 6, 7, 4, 4]
      G2: [6, 2, 8, 8, 2]
  - title: IIWFedAvg weight by zone (%), W_close <= 2 hops, W_mod 3-4, W_far >= 5
    rows: [W_close, W_mod, W_far]
    columns: fault
    value: weight_zones_percent.{row}
    digits: 1
    paper:
      W_close: [0.0, 23.4, 21.6, 12.2, 10.7]
      W_mod: [76.6, 0.0, 10.1, 23.5, 27.5]
      W_far: [23.4, 76.6, 68.2, 64.3, 61.8]
