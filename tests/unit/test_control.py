"""Feedback linearization under CPFL, CPFL stabilizes F1..F5, and the open-loop F1 case."""

import math

import numpy as np
import pytest

from fedgrid.plant import control
from fedgrid.plant.dynamics import swing_rhs
from fedgrid.plant.metrics import angle_spread_from_coi
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.plant.simulator import Plant
from fedgrid.plant.trajectory import step_index
from fedgrid.testbed.contracts.scenario import load_scenario, parse_scenario
from fedgrid.testbed.runs.run_metrics import run_metrics
from tests.support import SCENARIOS


def test_control_laws():
    omega, dev = np.array([0.2, -0.1]), np.array([0.3, 0.0])
    p_d = control.dpfl(omega, dev, 0.5, 0.005)
    assert np.allclose(p_d, [-(0.5 * 0.2 + 0.005 * 0.3), 0.05])
    pa_hat = np.array([1.0, -2.0])
    assert np.allclose(control.feedback_linearizing(pa_hat, omega, dev, 0.5, 0.005), -(pa_hat - p_d))


@pytest.mark.parametrize("fault", ["F1", "F2", "F3", "F4", "F5"])
def test_cpfl_feedback_linearizes_every_step_and_stabilizes(fault, model):
    sc = load_scenario(SCENARIOS / f"{fault.lower()}_cpfl.yaml")
    ps = sc.plant
    tr = run_scenario(sc, model).trajectory
    # Replay the topology step by step and evaluate the swing RHS at each recorded state.
    topo = Plant(model, ps.dt, np.full(10, ps.damping), list(sc.events))
    k_act = step_index(sc.activation_time, ps.dt)
    delta_star = tr.delta[k_act]
    worst = 0.0
    for k in range(ps.n_steps + 1):
        topo.k = k
        topo.switch()
        if k < k_act:
            continue
        _, d_omega = swing_rhs(tr.delta[k], tr.omega[k], tr.p_u[k], topo.c_mat, topo.s_mat,
                               model.machines.p_mech, topo.damping, topo.inv_m)
        lhs = model.inertia_m * d_omega
        linear = -(ps.damping + ps.alpha) * tr.omega[k] - ps.beta * (tr.delta[k] - delta_star)
        worst = max(worst, float(np.max(np.abs(lhs - linear))))
    assert worst < 1e-9
    m = run_metrics(tr.t, tr.delta, tr.omega, tr.p_u, sc, model.case)
    assert m["stabilized"] and math.isfinite(m["average_stability_time_s"])
    assert abs(tr.omega[-1]).max() < ps.stability_band
    assert m["synchronous"]  # no pole slips, though under F4 G9 swings beyond pi from its start and back


def test_dpfl_with_g1_on_cpfl_settles_f2_after_the_nine_machines_slip_one_pole_together(model):
    sc = load_scenario(SCENARIOS / "f2_dpfl.yaml")
    tr = run_scenario(sc, model).trajectory
    m = run_metrics(tr.t, tr.delta, tr.omega, tr.p_u, sc, model.case)
    assert m["stabilized"] and not m["synchronous"]
    assert [m["generators"][g]["pole_slips"] for g in sc.deployment] == [0] + [1] * 9


def _max_spread(sc, model):
    tr = run_scenario(sc, model).trajectory
    return angle_spread_from_coi(tr.delta, model.case.inertia_s).max()


def test_open_loop_f1_loses_synchronism_and_a_faster_clearing_does_not(model):
    path = SCENARIOS / "f1_open_loop.yaml"
    sc = load_scenario(path)
    assert sc.plant.damping == 0.0 and set(sc.deployment.values()) == {"none"}
    assert sc.fault.t_clear - sc.fault.t_fault == pytest.approx(0.25)
    assert _max_spread(sc, model) > math.pi
    import yaml

    raw = yaml.safe_load(path.read_text())
    raw["grid"]["fault"] = {"name": "F1", "t_clear": 0.55}
    assert _max_spread(parse_scenario(raw), model) < math.pi
