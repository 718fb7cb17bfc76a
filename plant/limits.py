"""The physical bounds the plant holds what it is sent, and its own state, to (pure functions).

A process with a valid credential may still lie: an agent may ask its ESS for any finite
set-point (1e6 pu, 1.7e308 pu). The plant never applies more than a storage beside one
machine could deliver, and never integrates a state the model no longer describes.

- **Set-point bound** (``setpoint_bound``): ``|P_u,i| <= 10 sum_j |P_m,j|`` pu, ten times
  the whole generation of the case at its operating point (630 pu on IEEE 39, 100 MVA
  base): a set-point an order of magnitude beyond everything the grid generates is no control
  action. Beyond it a set-point saturates (with its sign), before the ESS ratings
  (``plant.ess``, the physical bound where a scenario sets them) act on what is left. It is
  generous on purpose: the paper's laws ask up to 22 pu on IEEE 39 (a third of its
  generation) and 4.2 pu on the 3-machine test case (more than its 3.2 pu), and the bound
  must never touch an honest run. Within it a set-point can still drive a machine out of the
  model: the state bound ends such a run.
- **State**: every rotor angle and speed deviation finite (``state_problem``), or the run
  ends there, and its metrics say so (``testbed.runs.run_metrics``: the trajectory is
  incomplete, never stabilized). A finite state beyond physical sense is reported, not
  ended (``beyond_bound``): once a speed deviation exceeds ``OMEGA_LIMIT_RAD_S``, half the
  synchronous speed (188.5 rad/s at 60 Hz; a real overspeed trip acts near 0.1 omega_s), the
  classical model no longer describes that machine, and the plant says so in an event. The
  run goes on, because honest runs get there too: IEEE 39's open loop on F1 reaches it at
  8.9 s, and its record is the paper's baseline.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fedgrid.plant.dynamics import OMEGA_S

OMEGA_LIMIT_RAD_S = OMEGA_S / 2.0  # rad/s: a speed deviation of half the synchronous speed


SETPOINT_BOUND_FACTOR = 10.0  # the set-point bound in units of the case's whole generation


def setpoint_bound(p_mech: np.ndarray) -> float:
    """The largest |ESS set-point| the plant applies (pu): ten times the case's whole generation."""
    return SETPOINT_BOUND_FACTOR * float(np.abs(p_mech).sum())


def saturate(p_u: float, bound: float) -> float:
    """``p_u`` (pu) within ``[-bound, bound]``; ``p_u`` itself (the same float) inside."""
    return p_u if -bound <= p_u <= bound else math.copysign(bound, p_u)


@njit(cache=True)
def _within(delta: np.ndarray, omega: np.ndarray, limit: float) -> bool:
    for i in range(omega.shape[0]):
        if not (-limit <= omega[i] <= limit) or not math.isfinite(delta[i]):
            return False
    return True


def within_bounds(delta: np.ndarray, omega: np.ndarray) -> bool:
    """Whether every rotor angle (rad) is finite and every speed deviation (rad/s) within
    ``OMEGA_LIMIT_RAD_S``: the one look a step needs (``state_problem`` and ``beyond_bound``
    only when it fails; NaN fails it)."""
    return _within(delta, omega, OMEGA_LIMIT_RAD_S)


def state_problem(delta: np.ndarray, omega: np.ndarray, gens, t: float) -> str | None:
    """Why the state at ``t`` (s) cannot be integrated on, or None: a non-finite rotor angle
    or speed deviation (names the first machine)."""
    bad = ~(np.isfinite(delta) & np.isfinite(omega))
    if not bad.any():
        return None
    return f"the state of {gens[int(np.flatnonzero(bad)[0])]} is not finite at t = {t:.2f} s"


def beyond_bound(omega: np.ndarray) -> np.ndarray:
    """The machines whose speed deviation exceeds ``OMEGA_LIMIT_RAD_S`` (indices)."""
    return np.flatnonzero(np.abs(omega) > OMEGA_LIMIT_RAD_S)
