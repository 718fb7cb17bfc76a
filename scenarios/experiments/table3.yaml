# The paper's Table III: average stability time (s) over G2..G10 under the unseen faults
# F2..F5 for CPFL, DPFL (G1 keeps CPFL, the testbed convention) and IIWFedAvg trained on F1
# without and with RoCoF, at 100 % decentralized deployment. The two IIWFedAvg models are
# trained once per seed (the model cache) and used for all four faults. Three seeds (the
# training's initialization and batches): each cell is a mean with its 95 % interval.
experiment: table3
description: Average stability times (s) under unseen faults, CPFL / DPFL / IIWFedAvg w/o and w/ RoCoF (paper Table III)
base: ../f2_full_decentral.yaml
seeds: 3
variants:
  fault:
    F2: {grid: {fault: F2}}
    F3: {grid: {fault: F3}}
    F4: {grid: {fault: F4}}
    F5: {grid: {fault: F5}}
  controller:
    CPFL: {deployment: {default: cpfl}, training: null, federation: null}
    DPFL: {deployment: {default: dpfl}, training: null, federation: null}
    IIW_noRoCoF: {training: {rocof: false}}
    IIW_RoCoF: {}
tables:
  - title: Average stability time (s), G2..G10, 300 s window
    rows: fault
    columns: controller
    value: average_stability_time_s
    paper:
      F2: [11.5, 87.9, 82.4, 8.7]
      F3: [14.9, inf, inf, inf]
      F4: [8.7, inf, 64.7, 2.9]
      F5: [12.5, 75.8, 85.4, 38.9]
  - title: Pole slips against G1 (none = synchronous; the paper's stability time does not see them)
    rows: fault
    columns: controller
    value: pole_slips
comparisons:
  - title: "RoCoF in the features: IIWFedAvg with - without, average stability time (s)"
    axis: controller
    a: IIW_RoCoF
    b: IIW_noRoCoF
    value: average_stability_time_s
