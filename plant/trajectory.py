"""The recorded trajectory of a run (what ``trajectory.npz`` holds)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fedgrid.plant.metrics import rocof


def step_index(t: float, dt: float) -> int:
    """The step whose boundary is at time ``t`` (s)."""
    return int(round(t / dt))  # noqa: RUF046 (t / dt may be a numpy float)


@dataclass
class Trajectory:
    """Samples k = 0..N at t_k = k dt. ``p_u[k]`` is the set-point held over [t_k, t_{k+1}];
    ``source[k, i]`` is the ``Source.code`` of who computed it (``plant.modes``; ``missing``: no
    action arrived, 0).
    Column i is generator ``gens[i]`` (the case's order).

    With ESS ratings (``scenario.ess``) also ``p_ess[k]``, the power the ESS delivered over
    [t_k, t_{k+1}) (the set-point saturated, ``plant.ess``), and ``soc[k]``, the state of
    charge at t_k (NaN for a store without an energy capacity); without ratings both are None
    (and ``trajectory.npz`` has neither)."""

    t: np.ndarray  # s [N+1]
    delta: np.ndarray  # rad [N+1, n_gen]
    omega: np.ndarray  # rad/s [N+1, n_gen]
    p_u: np.ndarray  # pu [N+1, n_gen]
    source: np.ndarray = field(default=None)  # int8 [N+1, n_gen]: Source codes
    gens: tuple[str, ...] = ()
    p_ess: np.ndarray | None = None  # pu [N+1, n_gen]: applied ESS power (ratings only)
    soc: np.ndarray | None = None  # fraction [N+1, n_gen]: state of charge (ratings only)

    @property
    def rocof(self) -> np.ndarray:
        """rad/s^2, backward difference of consecutive samples."""
        return rocof(self.omega, float(self.t[1] - self.t[0]))

    @classmethod
    def empty(cls, n_steps: int, dt: float, gens: tuple[str, ...], ess: bool = False) -> Trajectory:
        """Zeros for k = 0..n_steps; ``ess``: with the ``p_ess`` and ``soc`` arrays."""
        n, m = n_steps + 1, len(gens)
        return cls(np.arange(n) * dt, np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m)),
                   np.zeros((n, m), dtype=np.int8), tuple(gens),
                   np.zeros((n, m)) if ess else None, np.zeros((n, m)) if ess else None)

    def head(self, n: int) -> Trajectory:
        """The first ``n`` samples (k = 0..n-1): the record of a run that ended early."""
        def cut(a):
            return None if a is None else a[:n].copy()

        return Trajectory(cut(self.t), cut(self.delta), cut(self.omega), cut(self.p_u), cut(self.source), self.gens,
                          cut(self.p_ess), cut(self.soc))

    def record_ess(self, k: int, p_applied: np.ndarray | None, soc: np.ndarray | None) -> None:
        """Sample k of the ESS arrays (nothing without ratings)."""
        if self.p_ess is not None:
            self.p_ess[k] = p_applied
            self.soc[k] = soc
