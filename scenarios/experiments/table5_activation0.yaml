# Table V again with the controllers switched on at t = 0 (plant.activation: 0: during the
# fault, in training and in the test) instead of at clearing (the testbed's convention). Not in the
# paper: it tests whether the paper's far-field nadirs come from controllers that act during
# the fault. Stability times count from activation, so they are not comparable with table5.yaml.
experiment: table5_activation0
description: F3 diagnostic as table5.yaml, controllers on from t = 0 (during the fault)
base: ../f3_full_decentral.yaml
variants:
  train:
    F1: {training: {fault: F1}, plant: {activation: 0.0}}
    F2: {training: {fault: F2}, plant: {activation: 0.0}}
    F3: {training: {fault: F3}, plant: {activation: 0.0}}
    F4: {training: {fault: F4}, plant: {activation: 0.0}}
    F5: {training: {fault: F5}, plant: {activation: 0.0}}
tables:
  - title: Top-2 generators by nadir and by DF_i on F3 (generator value (hops to F3))
    rows: train
    columns: [nadir.1, nadir.2, df_percent.1, df_percent.2]
    value: top.{col}
    digits: 2
    paper:
      F1: ["G2 3.5 (8 hops)", "G3 3.4 (7 hops)", "G7 64.7 (2 hops)", "G6 60.1 (1 hops)"]
      F2: ["G9 2.17 (7 hops)", "G8 2.13 (7 hops)", "G7 79.9 (2 hops)", "G6 73.4 (1 hops)"]
      F3: ["G10 2.69 (7 hops)", "G5 2.66 (5 hops)", "G5 65.7 (5 hops)", "G9 63.3 (7 hops)"]
      F4: ["G3 3.9 (7 hops)", "G2 3.8 (8 hops)", "G7 72.4 (2 hops)", "G6 69.6 (1 hops)"]
      F5: ["G9 2.8 (7 hops)", "G8 2.8 (5 hops)", "G7 71.7 (2 hops)", "G6 70.8 (1 hops)"]
  - title: Average stability time (s) on F3 (paper - all five fail to stabilize)
    rows: train
    columns: [avg]
    value: average_stability_time_s
    paper: {F1: [inf], F2: [inf], F3: [inf], F4: [inf], F5: [inf]}
