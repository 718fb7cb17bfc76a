"""The AC power flow reproduces MATPOWER's stored case39 solution."""

import numpy as np

from fedgrid.plant.network import load_ieee39
from fedgrid.plant.powerflow import solve_power_flow


def test_reproduces_stored_solution():
    case = load_ieee39()
    pf = solve_power_flow(case)
    assert np.max(np.abs(pf.vm - case.vm_stored)) < 1e-6
    assert np.max(np.abs(np.rad2deg(pf.va) - case.va_stored_deg)) < 1e-4


def test_losses_and_slack_output():
    case = load_ieee39()
    pf = solve_power_flow(case)
    assert abs(pf.losses * case.base_mva - 43.64) < 0.005
    slack = case.gen_by_name("G2")  # bus 31
    assert abs(pf.s_gen[slack].real * 100 - 677.871) < 1e-3
    assert abs(pf.s_gen[slack].imag * 100 - 221.574) < 1e-3


def test_generator_numbering_follows_the_paper():
    case = load_ieee39()
    buses = [int(case.bus_ids[b]) for b in case.gen_bus]
    assert buses == [39, 31, 32, 33, 34, 35, 36, 37, 38, 30]
    assert case.inertia_s[0] == 500.0 and case.inertia_s[-1] == 42.0
