# Kundur's two-area system (4 machines; plant/data/kundur/): fault F1 (bus 7, one of the three tie circuits 7-8 opens), on at 0.5 s, cleared at 0.75 s,
# under centralized PFL at every generator (the reference, the machine of largest H, included).
name: kundur_f1_cpfl
description: kundur F1, CPFL at every generator
seed: 0
plant:
  dt: 0.01          # s
  horizon: 100.0    # s
grid:
  case: kundur
  fault: F1
deployment:
  default: cpfl
