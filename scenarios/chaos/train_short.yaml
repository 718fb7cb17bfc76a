name: chaos_train
description: A short training (F1, 20 s, 3 rounds of IIWFedAvg over G2..G5, small ChebyKAN), then F2 for 5 s at 100 % decentralized, for chaos trials
plant:
  horizon: 5.0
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
  clients: [G2, G3, G4, G5]
  round_timeout_s: 30.0
