# Train on fault F1 (1000 s under CPFL, every agent recording only its own PMU samples and its
# label P_a,i), 20 rounds of federated learning (FedAvg (uniform mean) with RoCoF), then execute
# fault F3 with G2..G10 under their local learned controllers (100 % decentralized); G1 keeps CPFL.
name: f3_full_decentral_fedavg
description: F3 at 100 % decentralized deployment, FedAvg (uniform mean) with RoCoF, trained on F1
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F3
deployment:
  default: nn
  G1: cpfl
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
  strategy: fedavg
  rounds: 20
