"""Control laws as pure functions (all powers in pu on 100 MVA, omega in rad/s, angles rad).

- DPFL (local): ``P_d = -(alpha omega + beta (delta - delta*))``
- CPFL (central): ``P_u = -(P_a - P_d)`` with ``P_a = P_m - P_e(all angles, topology)``
- learned (local): ``P_u = -(Pa_hat - P_d)`` for any estimate ``Pa_hat`` of ``P_a``

With CPFL the swing equation becomes linear at the sampling instant:
``M d(omega)/dt = -(D + alpha) omega - beta (delta - delta*)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from plant.dynamics import electrical_power

NONE, DPFL, CPFL = 0, 1, 2  # mode codes of ``deployment_setpoints``


@njit(cache=True)
def dpfl(omega, delta_dev, alpha, beta):
    """Decentralized PFL set-point ``P_d`` from local measurements only."""
    return -(alpha * omega + beta * delta_dev)


@njit(cache=True)
def accelerating_power(delta, c_mat, s_mat, p_mech):
    """``P_a = P_m - P_e`` [n_gen] at angles ``delta`` for the topology behind (C, S)."""
    return p_mech - electrical_power(delta, c_mat, s_mat)


@njit(cache=True)
def feedback_linearizing(p_accel, omega, delta_dev, alpha, beta):
    """``P_u = -(P_a - P_d)``: CPFL when ``p_accel`` is the true P_a, the learned law when it
    is an estimate ``Pa_hat``."""
    return -(p_accel - dpfl(omega, delta_dev, alpha, beta))


@njit(cache=True)
def cpfl(delta, omega, delta_star, c_mat, s_mat, p_mech, alpha, beta):
    """Centralized PFL set-points [n_gen]: needs every rotor angle and the current topology."""
    return feedback_linearizing(accelerating_power(delta, c_mat, s_mat, p_mech), omega, delta - delta_star, alpha, beta)


@njit(cache=True)
def deployment_setpoints(codes, delta, omega, delta_star, c_mat, s_mat, p_mech, alpha, beta):
    """Set-points [n_gen] for per-generator modes ``codes`` (NONE / DPFL / CPFL)."""
    p_d = dpfl(omega, delta - delta_star, alpha, beta)
    out = np.zeros(delta.shape[0])
    need_pa = False
    for i in range(codes.shape[0]):
        if codes[i] == CPFL:
            need_pa = True
        elif codes[i] == DPFL:
            out[i] = p_d[i]
    if need_pa:
        p_a = accelerating_power(delta, c_mat, s_mat, p_mech)
        for i in range(codes.shape[0]):
            if codes[i] == CPFL:
                out[i] = -(p_a[i] - p_d[i])
    return out
