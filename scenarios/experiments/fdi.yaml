# False data injection on the measurements (issue 23): does full decentralization contain a
# measurement attack? The same lie on G10's measurements, told where each architecture reads
# them: under CPFL on G10's entry of the PDC feed the center computes every command from
# (target pdc), under full decentralization on G10's own PMU its agent acts on (target
# local_pmu). A speed bias of 0.1 rad/s, a rotor-angle bias of 0.2 rad (the angle enters
# every machine's accelerating power at the center) and a replay of the first 5 s of the swing
# from 30 s to 60 s; the whole run from 1 s for the biases. Three seeds (the learned model's;
# CPFL's cells repeat).
experiment: fdi
description: CPFL under false data on the PDC feed vs full decentralization under the same on the local PMU, F2 and F3
base: ../f2_full_decentral.yaml
seeds: 3
variants:
  fault:
    F2: {grid: {fault: F2}}
    F3: {grid: {fault: F3}}
  arm:
    CPFL: {deployment: {default: cpfl}, training: null, federation: null}
    CPFL_pdc_bias_omega: {deployment: {default: cpfl}, training: null, federation: null,
                          adversaries: [{gen: G10, attack: bias, target: pdc, value: 0.1, window: [1.0, 300.0]}]}
    CPFL_pdc_bias_delta: {deployment: {default: cpfl}, training: null, federation: null,
                          adversaries: [{gen: G10, attack: bias, target: pdc, signal: delta, value: 0.2, window: [1.0, 300.0]}]}
    CPFL_pdc_replay: {deployment: {default: cpfl}, training: null, federation: null,
                      adversaries: [{gen: G10, attack: replay, target: pdc, record: [0.25, 5.25], window: [30.0, 60.0]}]}
    decentral: {}
    decentral_local_bias_omega: {adversaries: [{gen: G10, attack: bias, value: 0.1, window: [1.0, 300.0]}]}
    decentral_local_bias_delta: {adversaries: [{gen: G10, attack: bias, signal: delta, value: 0.2, window: [1.0, 300.0]}]}
    decentral_local_replay: {adversaries: [{gen: G10, attack: replay, record: [0.25, 5.25], window: [30.0, 60.0]}]}
tables:
  - title: Average stability time (s), G2..G10
    rows: arm
    columns: fault
    value: average_stability_time_s
  - title: Pole slips against G1 (none = synchronous)
    rows: arm
    columns: fault
    value: pole_slips
  - title: G10's ESS energy (pu s), the attacked machine's storage
    rows: arm
    columns: fault
    value: generators.G10.ess_energy_pu_s
  - title: ESS energy of G2..G10 (MWh)
    rows: arm
    columns: fault
    value: ess_energy_mwh
    digits: 2
  - title: Steady ESS set-point (pu), the largest mean |P_ESS| over the last 10 s among G2..G10
    rows: arm
    columns: fault
    value: ess_steady_pu
    digits: 3
  - title: Time to synchronism (s), the last of G2..G10
    rows: arm
    columns: fault
    value: time_to_synchronism_s
