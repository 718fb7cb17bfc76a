# Fault F4 (bus 29, trip 28-29; on at 0.5 s, cleared at 0.75 s) under decentralized PFL at G2..G10;
# G1 (the equivalent of the rest of the interconnection) keeps CPFL (docs/ARCHITECTURE.md, "Model conventions").
name: f4_dpfl
description: F4, DPFL at G2..G10 (local PMU only), G1 CPFL
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F4
deployment:
  default: dpfl
  G1: cpfl
