# Train on fault F1 (1000 s under CPFL, every agent recording only its own PMU samples and its
# label P_a,i), 20 rounds of federated learning (IIWFedAvg without RoCoF), then execute
# fault F5 with G2..G10 under their local learned controllers (100 % decentralized); G1 keeps CPFL.
name: f5_full_decentral_no_rocof
description: F5 at 100 % decentralized deployment, IIWFedAvg without RoCoF, trained on F1
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F5
deployment:
  default: nn
  G1: cpfl
training:
  fault: F1
  horizon: 1000.0   # s
  rocof: false
  hidden: [32, 16]
  degree: 4
  epochs: 1
  batch_size: 256
  learning_rate: 0.001
federation:
  strategy: iiwfedavg
  rounds: 20
