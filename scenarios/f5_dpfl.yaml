# Fault F5 (bus 5, trip 5-8; on at 0.5 s, cleared at 0.75 s) under decentralized PFL at G2..G10;
# G1 (the equivalent of the rest of the interconnection) keeps CPFL (docs/ARCHITECTURE.md, "Model conventions").
name: f5_dpfl
description: F5, DPFL at G2..G10 (local PMU only), G1 CPFL
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F5
deployment:
  default: dpfl
  G1: cpfl
