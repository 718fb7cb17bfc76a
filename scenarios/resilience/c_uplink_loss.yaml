# (c) Training with 20 % loss on every agent's uplink to the aggregator (each update lost with
# p = 0.2, seeded): rounds close with the clients whose update got through; then F2 at 100 %
# decentralized deployment.
name: c_uplink_loss
description: IIWFedAvg training with 20 % uplink loss, then F2 decentralized
seed: 0
plant:
  dt: 0.01          # s
  horizon: 300.0    # s
grid:
  fault: F2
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
  strategy: iiwfedavg
  rounds: 20
  round_timeout_s: 20.0   # wall s: only a round where fewer than a majority can answer waits this long
network:
  - {kind: loss, link: "*->aggregator", p: 0.2, rounds: [1, 20]}
