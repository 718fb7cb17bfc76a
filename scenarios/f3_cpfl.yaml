# Fault F3 (bus 22, trip 21-22; on at 0.5 s, cleared at 0.75 s) under centralized PFL at every generator.
name: f3_cpfl
description: F3, CPFL at G1..G10 (full PMU observability)
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F3
deployment:
  default: cpfl     # G2..G10
  G1: cpfl
