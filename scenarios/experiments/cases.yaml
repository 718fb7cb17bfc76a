# The shipped cases beyond IEEE 39 under the paper's laws (issue 24): Kundur's two areas, NPCC
# (46 machines) and WECC (29), each fault of the case's library (F1..F5) with the paper's
# timing (bolted, on at 0.5 s, cleared at 0.75 s by the trip), open loop (every machine, the
# reference too), DPFL at every agent (the reference under CPFL) and CPFL at every generator,
# 100 s. No learning: one run per cell (deterministic).
experiment: cases
description: Kundur, NPCC, WECC x their faults F1..F5 x open loop, DPFL, CPFL, 100 s
base: {name: cases, plant: {horizon: 100.0, metrics_window: 100.0}}
variants:
  case:
    kundur: {grid: {case: kundur}}
    npcc: {grid: {case: npcc}}
    wecc: {grid: {case: wecc}}
  fault:
    F1: {grid: {fault: F1}}
    F2: {grid: {fault: F2}}
    F3: {grid: {fault: F3}}
    F4: {grid: {fault: F4}}
    F5: {grid: {fault: F5}}
  method:
    open_loop: {deployment: {default: none, reference: none}}
    DPFL: {deployment: {default: dpfl}}
    CPFL: {deployment: {default: cpfl}}
tables:
  - title: Kundur, average stability time (s) over G2..G4
    rows: method
    columns: fault
    value: average_stability_time_s
    where: {case: kundur}
  - title: Kundur, pole slips against G1 (none = synchronous)
    rows: method
    columns: fault
    value: pole_slips
    where: {case: kundur}
  - title: NPCC, average stability time (s) over the 45 agents
    rows: method
    columns: fault
    value: average_stability_time_s
    where: {case: npcc}
  - title: NPCC, pole slips against G25 (none = synchronous)
    rows: method
    columns: fault
    value: pole_slips
    where: {case: npcc}
  - title: WECC, average stability time (s) over the 28 agents
    rows: method
    columns: fault
    value: average_stability_time_s
    where: {case: wecc}
  - title: WECC, pole slips against G18 (none = synchronous)
    rows: method
    columns: fault
    value: pole_slips
    where: {case: wecc}
