"""The local energy filter: a set-point that would pump energy into a machine's swing is
replaced by a dissipative one (``plant.energy_filter``; off by default, the paper's laws).

The swing equation ``M d(omega)/dt = P_a - D omega + P_u`` gives, for the kinetic energy of
the speed deviation ``W = M omega^2 / 2``, ``dW/dt = omega (P_a - D omega) + omega P_u``: the
ESS adds ``omega P_u`` to it. Where ``omega_i P_i > 0`` the set-point accelerates a machine
that is already fast (or brakes a slow one), so the filter gives ``P_i = -alpha omega_i``
there, the damping term of the law's own ``P_d`` (``omega P = -alpha omega^2 <= 0``: it only
takes energy out of the swing; no new constant). Elsewhere the law's set-point passes as it
is. A passivity-style guard in the spirit of Lyapunov-constrained frequency control (Cui,
Jiang, Zhang, "Reinforcement learning for optimal primary frequency control: a Lyapunov
approach", IEEE Trans. Power Systems 38(2), 2023; Cui, Jiang, Zhang, Shi, "Structured
neural-PI control with end-to-end stability and output tracking guarantees", NeurIPS 2023),
applied locally to any law. omega in rad/s (deviation from synchronous), powers in pu.
"""

from __future__ import annotations

import numpy as np


def filtered(p_u: float, omega: float, alpha: float) -> float:
    """One machine's set-point (pu) after the filter."""
    return -alpha * omega if omega * p_u > 0.0 else p_u


def filtered_array(p_u: np.ndarray, omega: np.ndarray, alpha: float) -> np.ndarray:
    """Every machine's set-points [n_gen] (pu) after the filter (a new array)."""
    return np.where(omega * p_u > 0.0, -alpha * omega, p_u)
