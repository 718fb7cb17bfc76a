# Aggregation strategies on the same data and seeds: FedAvg (uniform), sample-weighted
# FedAvg and IIWFedAvg (H_i / sum H), each trained on F1 with RoCoF and executed on F2..F5
# at 100 % decentralized deployment. The paper reports IIWFedAvg only (Table III, w/ RoCoF).
experiment: strategies
description: FedAvg vs sample-weighted FedAvg vs IIWFedAvg, average stability time (s) on F2..F5
base: ../f2_full_decentral.yaml
seeds: 3
variants:
  fault:
    F2: {grid: {fault: F2}}
    F3: {grid: {fault: F3}}
    F4: {grid: {fault: F4}}
    F5: {grid: {fault: F5}}
  strategy:
    FedAvg: {federation: {strategy: fedavg}}
    FedAvg_samples: {federation: {strategy: fedavg_samples}}
    IIWFedAvg: {federation: {strategy: iiwfedavg}}
tables:
  - title: Average stability time (s), G2..G10, 300 s window
    rows: fault
    columns: strategy
    value: average_stability_time_s
    paper:
      F2: [null, null, 8.7]
      F3: [null, null, inf]
      F4: [null, null, 2.9]
      F5: [null, null, 38.9]
  - title: Pole slips against G1 (none = synchronous)
    rows: fault
    columns: strategy
    value: pole_slips
comparisons:
  - title: "IIWFedAvg - FedAvg, average stability time (s)"
    axis: strategy
    a: IIWFedAvg
    b: FedAvg
    value: average_stability_time_s
  - title: "IIWFedAvg - sample-weighted FedAvg, average stability time (s)"
    axis: strategy
    a: IIWFedAvg
    b: FedAvg_samples
    value: average_stability_time_s
