"""Equilibrium, RK4 order, and the Kron-reduced network."""

import numpy as np

from fedgrid.plant.dynamics import electrical_power, swing_rhs
from fedgrid.plant.faults import contingency_events
from fedgrid.plant.network import load_ieee39
from fedgrid.plant.reduction import Topology
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.plant.simulator import Plant
from fedgrid.testbed.contracts.scenario import parse_scenario

IEEE39_FAULTS = load_ieee39().faults  # F1..F5, T1..T4 (plant/data/ieee39/faults.csv)


def test_operating_point_is_an_equilibrium(model):
    c, s = model.coupling(Topology())
    p_e = electrical_power(model.machines.delta0, c, s)
    assert np.max(np.abs(p_e - model.machines.p_mech)) < 1e-10
    d_delta, d_omega = swing_rhs(model.machines.delta0, np.zeros(10), np.zeros(10), c, s,
                                 model.machines.p_mech, np.full(10, 0.1), 1.0 / model.inertia_m)
    assert np.max(np.abs(d_omega)) < 1e-8
    assert np.max(np.abs(d_delta)) == 0.0


def test_100_s_without_events_leaves_the_state_unchanged(model):
    plant = Plant(model, 0.01, np.full(10, 0.1), [])
    for _ in range(10_000):
        plant.switch()
        plant.step(np.zeros(10))
    assert abs(plant.t - 100.0) < 1e-9
    assert np.max(np.abs(plant.delta - model.machines.delta0)) < 1e-8
    assert np.max(np.abs(plant.omega)) < 1e-8


def test_100_s_without_events_under_cpfl_stays_put(model):
    sc = parse_scenario({"name": "quiet", "plant": {"horizon": 100.0}, "deployment": {"default": "cpfl"}})
    tr = run_scenario(sc, model).trajectory
    assert np.max(np.abs(tr.delta - model.machines.delta0)) < 1e-8
    assert np.max(np.abs(tr.omega)) < 1e-8
    assert np.max(np.abs(tr.p_u)) < 1e-8


def _open_loop_state(model, dt, t_end=1.0):
    """Uncontrolled F1 trajectory (fault 0.5 s, cleared 0.75 s) evaluated at t_end."""
    f1 = IEEE39_FAULTS["F1"]
    plant = Plant(model, dt, np.full(10, 0.1), contingency_events(f1, 0.5, 0.75, None))
    for _ in range(int(round(t_end / dt))):
        plant.switch()
        plant.step(np.zeros(10))
    return np.concatenate([plant.delta, plant.omega])


def test_rk4_is_fourth_order(model):
    ref = _open_loop_state(model, 0.01 / 32)
    errors = [np.max(np.abs(_open_loop_state(model, dt) - ref)) for dt in (0.01, 0.005, 0.0025)]
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    assert errors[0] > 1e-9  # the trajectory is not trivial
    for r in ratios:
        assert 12.0 < r < 20.0, ratios


def test_fault_reduction_changes_the_network(model):
    pre = model.coupling(Topology())[1]
    bus = model.case.bus_index[11]
    on = model.coupling(Topology().with_fault(bus, None))[1]
    through_z = model.coupling(Topology().with_fault(bus, 0.0 + 0.01j))[1]
    assert np.max(np.abs(on - pre)) > 1.0
    # a fault through an impedance lies between no fault and a bolted one
    assert 0 < np.max(np.abs(through_z - pre)) < np.max(np.abs(on - pre))
    # clearing restores the pre-fault matrix exactly
    cleared = Topology().with_fault(bus, None).without_fault()
    assert np.array_equal(model.coupling(cleared)[1], pre)
