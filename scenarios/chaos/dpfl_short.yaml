name: chaos_dpfl
description: F2 under DPFL at G2..G10 (G1 CPFL), 10 s, for chaos trials
plant:
  horizon: 10.0
grid:
  fault: F2
deployment:
  default: dpfl
