# The five resilience scenarios of scenarios/resilience/ (each a whole scenario file), over
# three seeds: the seed sets the training's initialization and batches and the link-fault
# draws; (a) and (d) run the learned model only as a fallback, and process outages are timed
# by wall clock (not reproducible to the step). `testbed experiment scenarios/resilience/`
# runs the same five once each, with their own seed 0.
experiment: resilience
description: the resilience scenarios (a)..(e) over seeds, average stability time (s) and what the failures cost
seeds: 3
variants:
  scenario:
    a: ../resilience/a_wan_down_g6_g7.yaml
    b: ../resilience/b_aggregator_outage.yaml
    c: ../resilience/c_uplink_loss.yaml
    d: ../resilience/d_center_outage_f4.yaml
    e: ../resilience/e_g9_crash.yaml
tables:
  - title: "What each failure costs (mean ± 95 % CI over seeds)"
    rows: scenario
    columns: [average_stability_time_s, worst_nadir, fallback_steps, partial_rounds, messages_dropped]
    value: "{col}"
    digits: 2
  - title: Pole slips against G1, per seed (none = synchronous)
    rows: scenario
    columns: [pole_slips]
    value: "{col}"
