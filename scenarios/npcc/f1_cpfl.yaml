# NPCC (140 buses, 46 machines; plant/data/npcc/): fault F1 (bus 127, trip 127-132), on at 0.5 s, cleared at 0.75 s,
# under centralized PFL at every generator (the reference, the machine of largest H, included).
name: npcc_f1_cpfl
description: npcc F1, CPFL at every generator
seed: 0
plant:
  dt: 0.01          # s
  horizon: 100.0    # s
grid:
  case: npcc
  fault: F1
deployment:
  default: cpfl
