# Kundur's two-area system (4 machines; plant/data/kundur/): fault F1 (bus 7, one of the three tie circuits 7-8 opens) under decentralized PFL (each agent from its own PMU);
# the reference machine under CPFL.
name: kundur_f1_dpfl
description: kundur F1, DPFL at every agent, CPFL at the reference
seed: 0
plant:
  dt: 0.01          # s
  horizon: 100.0    # s
grid:
  case: kundur
  fault: F1
deployment:
  default: dpfl
