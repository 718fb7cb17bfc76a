# (b) Training with the aggregator killed (SIGKILL) once round 10 is complete and restarted
# 10 s later: it resumes from its checkpoint; then F2 at 100 % decentralized deployment.
# (Never taken from the model cache: the point is to watch the training.)
name: b_aggregator_outage
description: IIWFedAvg training with an aggregator outage after round 10 (back 10 s later), then F2 decentralized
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
outages:
  - {process: aggregator, action: kill, after_round: 10, back_after_s: 10.0}
