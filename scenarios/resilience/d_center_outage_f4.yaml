# (d) F4 under the centralized deployment with the control center killed at 1 s (during the
# fault-on swing, just after clearing at 0.75 s) and restarted at 30 s: the agents fall back to
# their learned controllers, G1 to DPFL, and return to CPFL when the center is back.
name: d_center_outage_f4
description: F4, CPFL, control center down from 1 s to 30 s (fallback to the learned model)
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F4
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
outages:
  - {process: center, action: kill, at: 1.0, back_at: 30.0}
