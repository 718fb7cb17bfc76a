# Kundur's two-area system (4 machines; plant/data/kundur/): train on F1 (1000 s under CPFL, every agent recording only its own PMU
# samples and its label P_a,i), 20 rounds of IIWFedAvg with RoCoF, then execute fault F2 (bus 8, one tie circuit 7-8 opens)
# with every agent under its local learned controller (100 % decentralized); the reference keeps CPFL.
name: kundur_f2_full_decentral
description: kundur F2 at 100 % decentralized deployment, IIWFedAvg with RoCoF, trained on F1
seed: 0
plant:
  dt: 0.01          # s
  horizon: 100.0    # s
grid:
  case: kundur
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
