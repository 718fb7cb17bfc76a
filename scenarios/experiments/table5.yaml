# The paper's Table V: IIWFedAvg (with RoCoF) trained on each of F1..F5 and tested on F3 at
# 100 % decentralized deployment; the two generators with the highest nadir and the two with
# the highest destabilizing fraction DF_i, with their hops to F3. Units: nadir in rad/s here
# (max |omega|), "pu" in the paper; DF in %.
experiment: table5
description: F3 diagnostic, top-2 generators by nadir and by DF for each training fault (paper Table V)
base: ../f3_full_decentral.yaml
seeds: 3
variants:
  train:
    F1: {training: {fault: F1}}
    F2: {training: {fault: F2}}
    F3: {training: {fault: F3}}
    F4: {training: {fault: F4}}
    F5: {training: {fault: F5}}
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
  - title: DF_i (%) on F3 of the generators that lead it here or in the paper
    rows: train
    columns: [G4, G5, G6, G7, G8, G9]
    value: generators.{col}.df_percent
    digits: 1
