# Teachers without a steady offset: the paper's CPFL and DPFL (G1 keeps CPFL, the testbed
# convention) beside the same laws with a washout on the angle term (plant.washout_s: the
# reference angle follows delta with T_w = 10 s, the conventional washout of a power system
# stabilizer, slower than every electromechanical swing here: chosen before any run, not on
# F1..F5) and with the local energy filter (plant.energy_filter: no set-point with
# omega_i P_i > 0), on F1..F5, with the ESS of G2..G10 unlimited (the paper's plant) or rated
# at 2 pu. Deterministic cells (no training, no link draws): one run each.
experiment: teachers
description: The paper's laws, with an angle washout (T_w = 10 s) and with the energy filter, on F1..F5, unlimited and 2 pu ESS
base: ../f2_cpfl.yaml
variants:
  fault:
    F1: {grid: {fault: F1}}
    F2: {grid: {fault: F2}}
    F3: {grid: {fault: F3}}
    F4: {grid: {fault: F4}}
    F5: {grid: {fault: F5}}
  controller:
    CPFL: {}
    CPFL_washout: {plant: {washout_s: 10.0}}
    CPFL_filter: {plant: {energy_filter: true}}
    DPFL: {deployment: {default: dpfl}}
    DPFL_washout: {deployment: {default: dpfl}, plant: {washout_s: 10.0}}
    DPFL_filter: {deployment: {default: dpfl}, plant: {energy_filter: true}}
  rating:
    unlimited: {}
    P2: {ess: {power_limit_pu: 2.0, G1: {power_limit_pu: null}}}
tables:
  - title: "Average stability time (s), G2..G10, 300 s window, unlimited ESS"
    rows: fault
    columns: controller
    value: average_stability_time_s
    where: {rating: unlimited}
  - title: "Pole slips against G1 (none = synchronous), unlimited ESS"
    rows: fault
    columns: controller
    value: pole_slips
    where: {rating: unlimited}
  - title: "Set-point at rest (pu): the largest mean |P_u| of G2..G10 over the last 10 s, unlimited ESS"
    rows: fault
    columns: controller
    value: ess_steady_pu
    where: {rating: unlimited}
    digits: 3
  - title: "ESS energy of G2..G10 over the window (MWh, |P| both ways), unlimited ESS"
    rows: fault
    columns: controller
    value: ess_energy_mwh
    where: {rating: unlimited}
    digits: 2
  - title: "Peak ESS power of G2..G10 (pu on 100 MVA), unlimited ESS"
    rows: fault
    columns: controller
    value: ess_peak_pu
    where: {rating: unlimited}
    digits: 2
  - title: "Average stability time (s), G2..G10, 300 s window, ESS of G2..G10 at 2 pu"
    rows: fault
    columns: controller
    value: average_stability_time_s
    where: {rating: P2}
  - title: "Pole slips against G1 (none = synchronous), ESS of G2..G10 at 2 pu"
    rows: fault
    columns: controller
    value: pole_slips
    where: {rating: P2}
  - title: "Set-point at rest (pu): the largest mean |P_u| of G2..G10 over the last 10 s, ESS of G2..G10 at 2 pu"
    rows: fault
    columns: controller
    value: ess_steady_pu
    where: {rating: P2}
    digits: 3
  - title: "ESS energy of G2..G10 over the window (MWh, |P| both ways), ESS of G2..G10 at 2 pu"
    rows: fault
    columns: controller
    value: ess_energy_mwh
    where: {rating: P2}
    digits: 2
  - title: "Peak ESS power of G2..G10 (pu on 100 MVA), ESS of G2..G10 at 2 pu"
    rows: fault
    columns: controller
    value: ess_peak_pu
    where: {rating: P2}
    digits: 2
