name: chaos_decentral
description: F2 for 10 s at 100 % decentralized (G2..G10 on the learned model of the short training), for chaos trials of the execution (--phases execute)
plant:
  horizon: 10.0
grid:
  fault: F2
deployment:
  default: nn
training:
  fault: F1
  horizon: 20.0
  hidden: [8]
  epochs: 2
  batch_size: 128
federation:
  strategy: iiwfedavg
  rounds: 3
  round_timeout_s: 30.0
