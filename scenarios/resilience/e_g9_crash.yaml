# (e) F2 at 100 % decentralized deployment with G9's agent crashing (SIGKILL) at 2 s and
# restarted 2 s (wall) later: meanwhile its ESS gets no set-point; the new process fetches the
# global model and delta* and takes over again.
name: e_g9_crash
description: F2 decentralized, agent G9 crashes at 2 s and is restarted 2 s later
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
  - {process: agent/G9, action: kill, at: 2.0, back_after_s: 2.0}
