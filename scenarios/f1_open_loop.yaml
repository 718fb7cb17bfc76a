# Fault F1 (bus 17, cleared at 0.75 s by tripping 17-18) with no control and no damping:
# the 0.25 s fault makes the machines lose synchronism.
name: f1_open_loop
description: F1 uncontrolled, D = 0 (no ESS action at any generator)
seed: 0
plant:
  dt: 0.01
  horizon: 20.0
  damping: 0.0
grid:
  fault: F1
deployment:
  default: none
  G1: none
