name: chaos_cpfl
description: "F2 under CPFL, 10 s, a short run for chaos trials (testbed chaos)"
plant:
  horizon: 10.0
grid:
  fault: F2
deployment:
  default: cpfl
