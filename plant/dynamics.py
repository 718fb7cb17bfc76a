"""Swing equations of the classical machines and a fixed-step RK4 step (numba-compiled).

State: rotor angles ``delta`` (rad) and speed deviations ``omega`` (rad/s), [n_gen] each.
``M_i d(omega_i)/dt = -D_i omega_i + P_m,i - P_e,i + P_u,i`` with ``M_i = 2 H_i / omega_s``.
The network enters through the coupling matrices ``C = E_i E_k G_ik`` and ``S = E_i E_k B_ik``
of the Kron-reduced admittance, so that
``P_e,i = sum_k C_ik cos(d_i - d_k) + S_ik sin(d_i - d_k)``
``      = cos d_i (C cos d - S sin d)_i + sin d_i (C sin d + S cos d)_i``.

Portable arithmetic: ``sin``/``cos`` of ``plant.portable_math``, every sum in index order,
numba without ``fastmath`` (no FMA contraction): the same bits on every x86-64 CPU.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fedgrid.plant.portable_math import sincos

OMEGA_S = 2.0 * np.pi * 60.0  # synchronous speed, rad/s


def coupling(e_internal: np.ndarray, y_reduced: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(C, S) = E_i E_k (G_ik, B_ik), pu power."""
    ee = np.outer(e_internal, e_internal)
    return np.ascontiguousarray(ee * y_reduced.real), np.ascontiguousarray(ee * y_reduced.imag)


@njit(cache=True, fastmath=False)
def electrical_power(delta, c_mat, s_mat):
    """P_e [n_gen] in pu at rotor angles ``delta`` (rad)."""
    n = delta.shape[0]
    cd = np.empty(n)
    sd = np.empty(n)
    for i in range(n):
        sd[i], cd[i] = sincos(delta[i])  # portable: libm's sin/cos differ by CPU
    out = np.empty(n)
    for i in range(n):
        a = 0.0
        b = 0.0
        for k in range(n):
            a += c_mat[i, k] * cd[k] - s_mat[i, k] * sd[k]
            b += c_mat[i, k] * sd[k] + s_mat[i, k] * cd[k]
        out[i] = cd[i] * a + sd[i] * b
    return out


@njit(cache=True)
def _accel(delta, omega, p_u, c_mat, s_mat, p_mech, damping, inv_m, out):
    """out <- d omega / dt (rad/s^2) at (delta, omega)."""
    p_e = electrical_power(delta, c_mat, s_mat)
    for i in range(delta.shape[0]):
        out[i] = (p_mech[i] - p_e[i] + p_u[i] - damping[i] * omega[i]) * inv_m[i]


def swing_rhs(delta, omega, p_u, c_mat, s_mat, p_mech, damping, inv_m):
    """(d delta/dt, d omega/dt) in (rad/s, rad/s^2)."""
    dw = np.empty_like(omega)
    _accel(delta, omega, p_u, c_mat, s_mat, p_mech, damping, inv_m, dw)
    return omega.copy(), dw


@njit(cache=True)
def rk4_step(delta, omega, p_u, c_mat, s_mat, p_mech, damping, inv_m, dt):
    """One classical RK4 step of length ``dt`` (s) with ``p_u`` held constant (ZOH).

    Returns the new (delta, omega)."""
    n = delta.shape[0]
    kw = np.empty((4, n))
    kd = np.empty((4, n))
    d = np.empty(n)
    w = np.empty(n)
    weights = (0.5, 0.5, 1.0)
    for i in range(n):
        kd[0, i] = omega[i]
    _accel(delta, omega, p_u, c_mat, s_mat, p_mech, damping, inv_m, kw[0])
    for stage in range(3):
        h = weights[stage] * dt
        for i in range(n):
            d[i] = delta[i] + h * kd[stage, i]
            w[i] = omega[i] + h * kw[stage, i]
            kd[stage + 1, i] = w[i]
        _accel(d, w, p_u, c_mat, s_mat, p_mech, damping, inv_m, kw[stage + 1])
    new_delta = np.empty(n)
    new_omega = np.empty(n)
    for i in range(n):
        new_delta[i] = delta[i] + dt / 6.0 * (kd[0, i] + 2.0 * kd[1, i] + 2.0 * kd[2, i] + kd[3, i])
        new_omega[i] = omega[i] + dt / 6.0 * (kw[0, i] + 2.0 * kw[1, i] + 2.0 * kw[2, i] + kw[3, i])
    return new_delta, new_omega
