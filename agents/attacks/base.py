"""What an attack is, for the registry (``agents.attacks``): one class per attack, one file each.

An attack has a ``name``, a ``stage`` (``training``: what a Byzantine FL client sends;
``measurement``: false data on a PMU signal as a process takes it in; ``setpoint``: the ESS
set-point a compromised agent sends), its ``params`` with their defaults (None: required, or
computed), the ``whole`` ones among them (counts), a ``summary`` and its ``source``. The hook
of its stage carries it out, inside the lying process's own role:

- training: ``poison(honest, start, params, ctx)`` -> the parameters sent instead of the
  ``honest`` update from ``start`` (the model it was sent); ``ctx`` is ``PoisonContext``;
  ``colluding`` attacks get every colluder's honest update of the round, ``keeps_history``
  ones the client's own earlier updates, ``draws`` ones a seeded generator; ``labels(y)``
  the labels it trains on (honest: ``y``);
- measurement: ``lie(memory, i, adv, k, t, delta, omega)`` -> the (delta, omega) passed on
  in the attack's window (``memory``: the ``Measurements`` holding the past frames);
  ``observe`` sees every true frame first (replay's recording), ``idle`` the frame as it
  stands outside the attack's window (freeze's last value);
  ``depth(params)`` the frames of the past it needs;
- setpoint: ``setpoint(p_u, params, generator)`` -> the set-point sent (pu);
  ``copies(params)`` the stale copies sent beside it per step.

Every random draw comes from ``rng`` (the scenario's seed, the liar's column, the round or
step, the attack's name): an attacked run is as reproducible as a clean one.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

TRAINING, MEASUREMENT, SETPOINT = "training", "measurement", "setpoint"
STAGES = (TRAINING, MEASUREMENT, SETPOINT)


def rng(seed: int, gen_index: int, when: int, attack: str) -> np.random.Generator:
    return np.random.default_rng([seed, gen_index, when, zlib.crc32(attack.encode())])


@dataclass(frozen=True)
class PoisonContext:
    """What a training attack may use besides the honest update: the federation's client
    count, the colluders' honest updates of the round (itself included; None unless
    ``colluding``), its own honest updates by round (``keeps_history``), the round (1-based)
    and the seeded generator of its draws."""

    n_clients: int
    n_colluders: int
    colluders: list | None = None
    history: dict | None = None
    round: int = 1
    generator: np.random.Generator | None = None


class Attack:
    name: ClassVar[str]
    stage: ClassVar[str]
    params: ClassVar[dict[str, float | None]] = {}
    whole: ClassVar[tuple[str, ...]] = ()
    summary: ClassVar[str] = ""
    source: ClassVar[str] = ""
    colluding: ClassVar[bool] = False
    keeps_history: ClassVar[bool] = False
    draws: ClassVar[bool] = False
    needs_record: ClassVar[bool] = False  # measurement: takes the scenario's record window (replay)

    # --- training
    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        return honest

    @staticmethod
    def labels(y: np.ndarray) -> np.ndarray:
        return y

    # --- measurement
    @staticmethod
    def depth(params: dict) -> int:
        return 0

    @staticmethod
    def observe(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> None:
        return None

    @staticmethod
    def idle(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> None:
        return None

    @staticmethod
    def lie(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        return delta, omega

    # --- set-point
    @staticmethod
    def setpoint(p_u: float, params: dict, generator: np.random.Generator | None) -> float:
        return p_u

    @staticmethod
    def copies(params: dict) -> int:
        return 0


def signal_index(adv) -> int:
    """1 for an attack on omega, 0 on delta: the entry of (delta, omega) it changes."""
    return 1 if adv.signal == "omega" else 0
