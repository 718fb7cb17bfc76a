"""The state the laws' damping terms pull a machine to: the one place the delta* rule is written.

Every law built on the paper's ``P_d = -(alpha (omega - omega_ref) + beta (delta - delta_ref))``
(DPFL, CPFL, the learned law's ``P_d`` and the features it is trained on) takes its
references from a ``SetpointReference``, wherever it runs: the plant (the reference machine,
the reference loop), the center (every machine, from the PDC frame) and each agent (its own
PMU). Angles in rad, speeds in rad/s (deviations from synchronous), times in s.

- ``plant.setpoint`` (the paper's delta*): ``activation`` takes delta at the activation step,
  ``pre_fault`` the angle at step 0 (the pre-fault equilibrium); omega_ref is 0.
- ``plant.washout_s`` (``T_w``; 0, the default, is the paper's law): from activation on,
  delta_ref follows delta through a first-order lag, so that the angle term fades at whatever
  equilibrium the grid settles in (``P_d -> -alpha omega -> 0`` at rest). With the newest
  sample delta_k held over the gap since the last one seen (k'), exactly:
  ``delta_ref_k = delta_k + a^(k - k') (delta_ref_k' - delta_k)``, ``a = exp(-dt / T_w)``.
- ``plant.washout_omega_s`` (0 default): the same lag on omega (omega_ref from 0 at activation).

A washed-out reference is its holder's own state: the center's follows the PDC frames, an
agent's its own PMU, the plant's the true state; a process restarted mid-run starts from
the plant's (``learn``, the ``grid`` message's ``delta_star``). The decay factors are
``portable_math.exp`` (the same bits on every CPU). Works on a float (an agent) or an
array [n_gen] (the plant, the center) alike.
"""

from __future__ import annotations

import numpy as np

from fedgrid.plant import portable_math


class SetpointReference:
    def __init__(self, rule: str, k_act: int, dt: float, washout_s: float = 0.0, washout_omega_s: float = 0.0,
                 initial=0.0):
        """``rule``: ``activation`` | ``pre_fault``; ``initial``: delta_ref before it is taken
        (rad: the model's delta0 at the plant and the center, 0 at an agent, which learns it)."""
        self.rule, self.k_act, self.dt = rule, k_act, dt
        self.washout_s, self.washout_omega_s = float(washout_s), float(washout_omega_s)
        self.delta_ref = initial.copy() if isinstance(initial, np.ndarray) else initial
        self.omega_ref = 0.0 * initial
        self.k = -1  # the last step taken
        self.known = False  # delta_ref taken (or learnt), or not needed before activation
        self._decay: dict[tuple[float, int], float] = {}

    @property
    def washout(self) -> bool:
        return self.washout_s > 0.0 or self.washout_omega_s > 0.0

    def take(self, k: int, delta, omega) -> None:
        """The state of step ``k`` (rad, rad/s) seen: delta* at its step, the lags after activation."""
        last, self.k = self.k, k
        if (k == 0 and self.rule == "pre_fault") or (k == self.k_act and self.rule == "activation"):
            self.delta_ref = delta.copy() if isinstance(delta, np.ndarray) else delta
            self.known = True
        elif k < self.k_act and self.rule == "activation":
            self.known = True  # taken at activation, before which nothing is controlled
        elif k > self.k_act and last >= self.k_act and self.known:
            gap = k - last
            if self.washout_s > 0.0:
                self.delta_ref = delta + self.decay(self.washout_s, gap) * (self.delta_ref - delta)
            if self.washout_omega_s > 0.0:
                self.omega_ref = omega + self.decay(self.washout_omega_s, gap) * (self.omega_ref - omega)

    def decay(self, tau_s: float, steps: int) -> float:
        """``exp(-steps dt / tau_s)``, the lag's factor over ``steps`` steps."""
        key = (tau_s, steps)
        a = self._decay.get(key)
        if a is None:
            a = self._decay[key] = portable_math.exp(-steps * self.dt / tau_s)
        return a

    def fixed_at(self, step: int | None) -> bool:
        """Whether delta_ref is in force at ``step`` (a ``grid`` answer of then carries it)."""
        return step is not None and not (self.rule == "activation" and step < self.k_act)

    def learn(self, delta_ref, step: int | None = None) -> None:
        """delta_ref from the plant (``get grid``, rad): taken if this holder has none; the
        fixed delta* also replaces its own (the plant's is the true state at its step)."""
        if not self.known or (not self.washout and step is not None):
            self.delta_ref = delta_ref.copy() if isinstance(delta_ref, np.ndarray) else delta_ref
            if self.washout and not self.known and step is not None:
                self.k = max(self.k, step)  # the lag goes on from the plant's reference of then
            self.known = True

    def delta_dev(self, delta):
        """``delta - delta_ref`` (rad)."""
        return delta - self.delta_ref

    def omega_dev(self, omega):
        """``omega - omega_ref`` (rad/s): omega itself without an omega washout."""
        return omega - self.omega_ref if self.washout_omega_s > 0.0 else omega


def of_scenario(scenario, initial=0.0) -> SetpointReference:
    """The reference a scenario's laws use (``plant.setpoint``, ``plant.washout_s``,
    ``plant.washout_omega_s``; ``scenario``: a ``testbed.contracts.scenario.Scenario``)."""
    ps = scenario.plant
    return SetpointReference(ps.setpoint, scenario.activation_step, ps.dt, ps.washout_s, ps.washout_omega_s, initial)
