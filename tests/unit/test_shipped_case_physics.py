"""Every shipped case holds its operating point and settles a fault under CPFL.

The equilibrium: 100 s without events under CPFL leave every angle and speed where the
power flow put them (the classical machines initialised from it: P_m = P_e). One fault of
each case's library, cleared by its trip, settles under CPFL with every machine in step
(the paper's law and gains, alpha 0.5, beta 0.005 pu; where the paper's 0.25 s clearing does
not settle within 100 s, 0.1 s does: docs/results.md "Other grids" says which and why)."""

import numpy as np
import pytest

from fedgrid.plant.network import SHIPPED_CASES
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.scenario import grid_model, parse_scenario
from fedgrid.testbed.runs.run_metrics import run_metrics

SETTLES = {  # case -> (fault, clearing time s, horizon s)
    "ieee39": ("F2", 0.75, 100.0), "kundur": ("F1", 0.75, 100.0), "ieee14": ("F1", 0.75, 10.0),
    "npcc": ("F3", 0.75, 100.0), "wecc": ("F2", 0.6, 100.0),
}


@pytest.mark.parametrize("case", list(SHIPPED_CASES))
def test_100_s_without_events_under_cpfl_hold_the_operating_point(case):
    sc = parse_scenario({"name": "quiet", "grid": {"case": case}, "plant": {"horizon": 100.0},
                         "deployment": {"default": "cpfl"}})
    model = grid_model(sc)
    tr = run_scenario(sc, model).trajectory
    assert np.max(np.abs(tr.delta - model.machines.delta0)) < 1e-8
    assert np.max(np.abs(tr.omega)) < 1e-8 and np.max(np.abs(tr.p_u)) < 1e-8


@pytest.mark.parametrize("case", list(SETTLES))
def test_one_fault_of_each_case_settles_under_cpfl(case):
    fault, t_clear, horizon = SETTLES[case]
    sc = parse_scenario({"name": "settle", "grid": {"case": case, "fault": {"name": fault, "t_clear": t_clear}},
                         "plant": {"horizon": horizon, "metrics_window": horizon}, "deployment": {"default": "cpfl"}})
    model = grid_model(sc)
    tr = run_scenario(sc, model).trajectory
    m = run_metrics(tr.t, tr.delta, tr.omega, tr.p_u, sc, model.case)
    assert m["stabilized"] and m["synchronous"], (m["average_stability_time_s"], m["max_angle_spread_rad"])
