"""What a control law is, for the registry (``plant.laws``): one class per law, one file each.

A law says who computes it (``computed_by``: ``agent`` from the generator's own PMU,
``center`` from the aligned PMU frame, ``nowhere``), whether it deploys the learned model
(``needs_model``), whether the reference machine (no agent: the plant computes it) may run it
(``on_reference``, only laws that need neither a model nor the center's state, or the center's
command), whether an agent may fall back to it (``fallback``), the int8 ``code`` of
``trajectory.source`` (0..4 are the built-ins' and ``missing``'s for good; a user's law takes
one from ``USER_CODES``) and the colour of its band in the report's sources figure.

Its set-point, in pu on the system base (100 MVA):
- ``local(x)`` for an agent's law (and the reference machine's): from ``LocalInputs``;
- ``central(p_a, omega_dev, delta_dev, alpha, beta)`` for a center's law: arrays [n_gen]
  from the frame's accelerating powers ``P_a = P_m - P_e`` (pu) and deviations (rad/s, rad).
The deviations are from the laws' references (``plant.setpoint_reference``: delta*, or the
washout's lag), so a law never writes the delta* rule itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

USER_CODES = range(8, 128)  # trajectory.source codes a user's law may take (int8; 5..7 kept for fedgrid's own)


@dataclass(frozen=True)
class LocalInputs:
    """What a local law sees at a step: its own PMU's deviations and the law's gains.

    ``omega`` (rad/s, minus omega_ref), ``delta_dev`` (rad, delta - delta_ref), ``rocof``
    (rad/s^2), ``t`` (s), ``alpha`` (pu per rad/s), ``beta`` (pu per rad), ``policy`` (the
    agent's learned model, ``agents.policy``; None where there is none)."""

    omega: float
    delta_dev: float
    rocof: float
    t: float
    alpha: float
    beta: float
    policy: Any = None


class ControlLaw:
    """A control law: class attributes for the table, a set-point method for where it runs."""

    name: ClassVar[str]
    code: ClassVar[int]
    summary: ClassVar[str]
    computed_by: ClassVar[str]  # "agent" | "center" | "nowhere"
    needs_model: ClassVar[bool] = False
    on_reference: ClassVar[bool] = False
    fallback: ClassVar[bool] = False
    colour: ClassVar[str] = "#8172b2"

    @staticmethod
    def local(x: LocalInputs) -> float:
        """The set-point (pu) of an agent's (or the reference machine's) law."""
        raise NotImplementedError

    @staticmethod
    def central(p_a, omega_dev, delta_dev, alpha, beta):
        """The set-points [n_gen] (pu) of a center's law, for every machine of the frame."""
        raise NotImplementedError
