"""The laws' references (plant/setpoint_reference.py): delta* by its rule, and the washout's lag,
against hand computations; one holder's scalar and another's array give the same bits."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fedgrid.plant.laws import dpfl
from fedgrid.plant.setpoint_reference import SetpointReference

DT, K_ACT = 0.01, 5


def test_without_washout_delta_star_is_taken_at_activation_and_held():
    ref = SetpointReference("activation", K_ACT, DT, initial=0.0)
    for k in range(K_ACT):
        ref.take(k, 0.1 * k, 0.2)
        assert ref.known and ref.delta_ref == 0.0
    ref.take(K_ACT, 0.7, 0.3)
    for k in range(K_ACT + 1, K_ACT + 50):
        ref.take(k, 2.0 + k, 1.0)
    assert ref.delta_ref == 0.7 and ref.omega_ref == 0.0
    omega = np.array([0.25, -0.5])
    assert ref.omega_dev(omega) is omega  # no omega washout: omega itself, the same bits


def test_pre_fault_takes_step_0():
    ref = SetpointReference("pre_fault", K_ACT, DT)
    assert not ref.known
    ref.take(0, 0.4, 0.0)
    ref.take(K_ACT, 0.9, 0.1)
    assert ref.known and ref.delta_ref == 0.4


def test_washout_lag_by_hand():
    tw = 2.0
    a = math.exp(-DT / tw)
    ref = SetpointReference("activation", K_ACT, DT, washout_s=tw)
    for k in range(K_ACT):
        ref.take(k, 0.0, 0.0)
    ref.take(K_ACT, 1.0, 0.0)  # delta* = 1.0 at activation, no lag yet
    assert ref.delta_ref == 1.0
    expect = 1.0
    for k in range(K_ACT + 1, K_ACT + 400):  # delta held at 1.5: the reference decays towards it
        ref.take(k, 1.5, 0.0)
        expect = 1.5 + a * (expect - 1.5)
        assert abs(ref.delta_ref - expect) <= 1e-15
    n = 399
    assert abs(ref.delta_dev(1.5) - 0.5 * a ** n) <= 1e-14  # dev = a^n (delta - delta*)
    # at rest (omega = 0, delta constant) the angle term fades: DPFL's set-point goes to 0
    assert abs(dpfl(0.0, ref.delta_dev(1.5), 0.5, 0.005) + 0.005 * 0.5 * math.exp(-n * DT / tw)) <= 1e-15


def test_a_gap_of_steps_is_the_lag_over_the_gap():
    tw = 1.0
    one, gap = SetpointReference("pre_fault", 0, DT, washout_s=tw), SetpointReference("pre_fault", 0, DT, washout_s=tw)
    for r in (one, gap):
        r.take(0, 0.0, 0.0)
    for k in (1, 2, 3):
        one.take(k, 2.0, 0.0)
    gap.take(3, 2.0, 0.0)  # steps 1 and 2 never seen (lost PMUs): delta held over the gap
    assert abs(one.delta_ref - gap.delta_ref) <= 4e-16 * 2.0


def test_omega_washout():
    tw = 0.5
    a = math.exp(-DT / tw)
    ref = SetpointReference("activation", 0, DT, washout_omega_s=tw)
    ref.take(0, 0.0, 0.3)
    assert ref.omega_ref == 0.0
    ref.take(1, 0.0, 0.3)
    assert abs(ref.omega_ref - 0.3 * (1 - a)) <= 1e-16
    assert abs(ref.omega_dev(0.3) - 0.3 * a) <= 1e-16
    assert ref.delta_ref == 0.0  # no angle washout


def test_learn_restarted_holder_and_the_fixed_delta_star():
    fixed = SetpointReference("activation", K_ACT, DT, initial=np.zeros(2))
    fixed.take(K_ACT, np.array([0.1, 0.2]), np.zeros(2))
    fixed.learn(np.array([0.3, 0.4]), K_ACT + 3)  # the plant's delta* replaces the center's own
    assert fixed.delta_ref.tolist() == [0.3, 0.4]
    lag = SetpointReference("activation", K_ACT, DT, washout_s=1.0, initial=np.zeros(2))
    lag.take(K_ACT, np.array([0.1, 0.2]), np.zeros(2))
    lag.learn(np.array([0.3, 0.4]), K_ACT + 3)  # the center's own lag is kept
    assert lag.delta_ref.tolist() == [0.1, 0.2]
    fresh = SetpointReference("activation", K_ACT, DT, washout_s=1.0)
    fresh.take(K_ACT + 10, 0.5, 0.0)  # restarted after activation: nothing of its own
    assert not fresh.known
    fresh.learn(0.3, K_ACT + 10)
    fresh.take(K_ACT + 11, 0.5, 0.0)
    assert fresh.known and abs(fresh.delta_ref - (0.5 + math.exp(-DT) * (0.3 - 0.5))) <= 1e-16


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-6, 6), st.floats(-3, 3)), min_size=3, max_size=30),
       st.floats(0.05, 20.0), st.floats(0.05, 20.0), st.integers(0, 2))
def test_an_agents_scalar_and_the_centers_array_agree_bit_for_bit(samples, tw, tw_omega, col):
    """The same samples through a float (an agent) and one column of an array (the center)."""
    scalar = SetpointReference("activation", 1, DT, tw, tw_omega, initial=0.0)
    vector = SetpointReference("activation", 1, DT, tw, tw_omega, initial=np.zeros(3))
    for k, (d, w) in enumerate(samples):
        scalar.take(k, d, w)
        delta, omega = np.full(3, 9.0), np.full(3, -9.0)
        delta[col], omega[col] = d, w
        vector.take(k, delta, omega)
    assert scalar.delta_ref == vector.delta_ref[col] and scalar.omega_ref == vector.omega_ref[col]
