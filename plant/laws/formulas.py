"""The control laws' formulas, plain Python (floats or numpy arrays; no compiled code).

Powers in pu on 100 MVA, omega in rad/s, angles in rad.
- DPFL (local): ``P_d = -(alpha omega + beta (delta - delta*))``
- CPFL (central): ``P_u = -(P_a - P_d)`` with the true ``P_a = P_m - P_e``
- learned (local): ``P_u = -(Pa_hat - P_d)`` for any estimate ``Pa_hat``
"""

from __future__ import annotations


def dpfl(omega, delta_dev, alpha, beta):
    """Decentralized PFL set-point ``P_d`` from local measurements only."""
    return -(alpha * omega + beta * delta_dev)


def feedback_linearizing(p_accel, omega, delta_dev, alpha, beta):
    """``P_u = -(P_a - P_d)``: CPFL when ``p_accel`` is the true P_a, the learned law when it
    is an estimate ``Pa_hat``."""
    return -(p_accel - dpfl(omega, delta_dev, alpha, beta))
