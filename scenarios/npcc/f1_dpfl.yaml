# NPCC (140 buses, 46 machines; plant/data/npcc/): fault F1 (bus 127, trip 127-132) under decentralized PFL (each agent from its own PMU);
# the reference machine under CPFL.
name: npcc_f1_dpfl
description: npcc F1, DPFL at every agent, CPFL at the reference
seed: 0
plant:
  dt: 0.01          # s
  horizon: 100.0    # s
grid:
  case: npcc
  fault: F1
deployment:
  default: dpfl
