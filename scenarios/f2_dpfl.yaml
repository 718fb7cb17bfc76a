# Fault F2 (bus 11, trip 10-11; on at 0.5 s, cleared at 0.75 s) under decentralized PFL at G2..G10;
# G1 (the equivalent of the rest of the interconnection) keeps CPFL (docs/ARCHITECTURE.md, "Model conventions").
name: f2_dpfl
description: F2, DPFL at G2..G10 (local PMU only), G1 CPFL
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F2
deployment:
  default: dpfl
  G1: cpfl
