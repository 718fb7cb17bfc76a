# (a) F2 under the centralized deployment (CPFL everywhere), with the WAN links of G6 and G7
# down from 1 s to 60 s: their PMUs do not reach the center and its commands do not reach
# them, so both agents run their learned controllers (trained on F1 with IIWFedAvg) meanwhile.
name: a_wan_down_g6_g7
description: F2, CPFL, G6 and G7 cut off from the center for 1..60 s (fallback to the learned model)
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F2
deployment:
  default: cpfl
runtime:
  fallback: nn
training:
  fault: F1
  horizon: 1000.0   # s
  rocof: true
  hidden: [32, 16]
  degree: 4
  epochs: 1
  batch_size: 256
  learning_rate: 0.001
federation:
  strategy: iiwfedavg
  rounds: 20
network:
  - {kind: link_down, link: "G6<->center", window: [1.0, 60.0]}
  - {kind: link_down, link: "G7<->center", window: [1.0, 60.0]}
