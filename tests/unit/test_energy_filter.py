"""The local energy filter (plant/energy_filter.py) against hand computations, and its effect
on the swing energy in the reference loop."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fedgrid.plant.energy_filter import filtered, filtered_array
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.scenario import parse_scenario
from tests.support import shipped

ALPHA = 0.5


def test_by_hand():
    assert filtered(0.3, 0.02, ALPHA) == -0.01  # would accelerate a fast machine: -alpha omega instead
    assert filtered(-0.3, -0.02, ALPHA) == 0.01  # would brake a slow one
    assert filtered(-0.3, 0.02, ALPHA) == -0.3  # brakes a fast machine: kept
    assert filtered(0.3, -0.02, ALPHA) == 0.3
    assert filtered(0.3, 0.0, ALPHA) == 0.3  # at synchronous speed nothing is pumped
    assert filtered_array(np.array([0.3, -0.3, 0.3]), np.array([0.02, 0.02, 0.0]), ALPHA).tolist() == [-0.01, -0.3, 0.3]


@settings(max_examples=200, deadline=None)
@given(st.floats(-20, 20), st.floats(-50, 50))
def test_the_filtered_set_point_never_pumps_energy_and_the_scalar_is_the_arrays(p_u, omega):
    out = filtered(p_u, omega, ALPHA)
    assert omega * out <= 0.0 or out == p_u and omega * p_u <= 0.0
    assert filtered_array(np.array([p_u]), np.array([omega]), ALPHA)[0] == out


def test_in_the_loop_every_applied_set_point_takes_energy_out_of_the_swing(model):
    raw = shipped("f2_cpfl") | {"plant": {"horizon": 10.0, "energy_filter": True}}
    tr = run_scenario(parse_scenario(raw), model).trajectory
    k_act = 75
    assert np.all(tr.omega[k_act:] * tr.p_u[k_act:] <= 0.0)
    paper = run_scenario(parse_scenario(shipped("f2_cpfl") | {"plant": {"horizon": 10.0}}), model).trajectory
    assert np.any(paper.omega[k_act:] * paper.p_u[k_act:] > 0.0)  # the paper's CPFL does pump, at times
