# NPCC (140 buses, 46 machines; plant/data/npcc/): train on F1 (1000 s under CPFL, every agent recording only its own PMU
# samples and its label P_a,i), 20 rounds of IIWFedAvg with RoCoF, then execute fault F2 (bus 131, trip 131-133)
# with every agent under its local learned controller (100 % decentralized); the reference keeps CPFL.
name: npcc_f2_full_decentral
description: npcc F2 at 100 % decentralized deployment, IIWFedAvg with RoCoF, trained on F1
seed: 0
plant:
  dt: 0.01          # s
  horizon: 100.0    # s
grid:
  case: npcc
  fault: F2
deployment:
  default: nn
training:
  fault: F1
  horizon: 1000.0   # s
  rocof: true
  hidden: [32, 16]
  degree: 4
  epochs: 1
  batch_size: 256
  learning_rate: 0.001
federation:
  strategy: iiwfedavg
  rounds: 20
