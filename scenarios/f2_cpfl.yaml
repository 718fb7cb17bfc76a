# Fault F2 (bus 11, trip 10-11; on at 0.5 s, cleared at 0.75 s) under centralized PFL at every generator.
name: f2_cpfl
description: F2, CPFL at G1..G10 (full PMU observability)
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F2
deployment:
  default: cpfl     # G2..G10
  G1: cpfl
