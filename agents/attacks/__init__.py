"""The attacks, as a registry (one module each, the hooks in ``base``), that the scenario
schema, its validation, the roles that lie and the docs read; and the machinery every attack
of a stage shares: ``poison`` (training), ``setpoint`` (set-point) and ``Measurements``
(measurement, with the past frames some attacks need).

A scenario may name its own attack as ``attack: package.module:Class`` (an ``Attack``
subclass of one of the three stages, importable where the processes run; its parameters
under ``params:``): resolving it registers it under its name in every process that reads the
scenario. ``adv`` is always a scenario's ``Adversary`` (``testbed.contracts.adversaries``: a
contract, read here by its attributes, not imported into this lower layer).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from fedgrid.agents.attacks.alie import Alie, alie_z
from fedgrid.agents.attacks.base import MEASUREMENT, SETPOINT, STAGES, TRAINING, Attack, PoisonContext, rng
from fedgrid.agents.attacks.bias import Bias
from fedgrid.agents.attacks.delay import Delay
from fedgrid.agents.attacks.flood import Flood
from fedgrid.agents.attacks.free_ride import FreeRide
from fedgrid.agents.attacks.freeze import Freeze
from fedgrid.agents.attacks.gaussian import Gaussian
from fedgrid.agents.attacks.invert import Invert
from fedgrid.agents.attacks.ipm import Ipm
from fedgrid.agents.attacks.label_flip import LabelFlip
from fedgrid.agents.attacks.noise import Noise
from fedgrid.agents.attacks.ramp import Ramp
from fedgrid.agents.attacks.random_setpoint import RandomSetpoint
from fedgrid.agents.attacks.replay import Replay
from fedgrid.agents.attacks.saturate import Saturate
from fedgrid.agents.attacks.scale import Scale
from fedgrid.agents.attacks.sign_flip import SignFlip
from fedgrid.agents.attacks.stale import Stale
from fedgrid.agents.attacks.step import Step
from fedgrid.agents.attacks.zero import Zero
from fedgrid.plant.user_classes import import_class

__all__ = ["BUILT_IN", "MEASUREMENT", "REGISTRY", "SETPOINT", "STAGES", "TRAINING", "Attack", "AttackError",
           "Measurements", "PoisonContext", "alie_z", "attack_of", "poison", "resolve", "rng", "setpoint"]

REGISTRY: dict[str, type[Attack]] = {cls.name: cls for cls in (
    SignFlip, Scale, Gaussian, Zero, Alie, Ipm, LabelFlip, Stale, FreeRide,  # training
    Bias, Ramp, Step, Noise, Replay, Freeze, Delay,  # measurement
    Invert, Saturate, RandomSetpoint, Flood)}  # set-point
"""Every attack known in this process by name: the built-ins, then the users' as they are resolved."""
BUILT_IN = tuple(REGISTRY)
_BY_SPEC: dict[str, type[Attack]] = {}


class AttackError(ValueError):
    pass


def resolve(spec: str) -> type[Attack]:
    """The attack a scenario names: a registered name, or ``module:Class`` (registered on the way)."""
    cls = REGISTRY.get(spec) or _BY_SPEC.get(spec)
    if cls is not None:
        return cls
    try:
        cls = import_class(spec, Attack, REGISTRY, "fedgrid.agents.attacks.Attack")
    except ValueError as exc:
        raise AttackError(str(exc)) from None
    name = getattr(cls, "name", None)
    if REGISTRY.get(name) is not cls:
        problems = []
        if not isinstance(name, str) or not name or ":" in name:
            problems.append("a name without ':'")
        elif name in REGISTRY:
            problems.append(f"a name no other attack has ({name!r} is {REGISTRY[name].__module__}'s)")
        if getattr(cls, "stage", None) not in STAGES:
            problems.append(f"a stage of {', '.join(STAGES)}")
        if not all(isinstance(k, str) and (v is None or isinstance(v, (int, float))) for k, v in cls.params.items()):
            problems.append("params {name: default or None}")
        if problems:
            raise AttackError(f"an attack with {'; '.join(problems)}")
        REGISTRY[name] = cls
    _BY_SPEC[spec] = cls
    return cls


def attack_of(adv) -> type[Attack]:
    """The class of a scenario's adversary (its ``attack``, a name or ``module:Class``)."""
    return resolve(adv.attack)


# --- training: the update a Byzantine client sends ----------------------------------------------

def poison(adv, honest: dict[str, np.ndarray], start: dict[str, np.ndarray], *, n_clients: int,
           colluders: list[dict[str, np.ndarray]] | None = None, history: dict[int, dict] | None = None,
           round_: int = 1, generator: np.random.Generator | None = None) -> dict[str, np.ndarray]:
    """The parameters a Byzantine client of attack ``adv`` sends in round ``round_``:
    ``honest`` is what honest local training from ``start`` (the model it was sent) gave;
    ``colluders`` the honest updates of every colluder of ``adv`` (itself included);
    ``history`` its own earlier updates by round; ``generator`` the draws. A label attack
    changes the training data instead (``Attack.labels``) and sends its honest result."""
    cls = attack_of(adv)
    if cls.stage != TRAINING:
        raise ValueError(f"{adv.attack} is not a training attack")
    ctx = PoisonContext(n_clients, len(adv.gens), colluders, history, round_, generator)
    return cls.poison(honest, start, dict(adv.params), ctx)


# --- execution: set-points ------------------------------------------------------------------------

def setpoint(adv, p_u: float, generator: np.random.Generator | None = None) -> float:
    """The set-point (pu) a compromised agent sends instead of the honest ``p_u`` (the copies
    a flood sends beside it: the role's, ``Attack.copies``)."""
    cls = attack_of(adv)
    if cls.stage != SETPOINT:
        raise ValueError(f"{adv.attack} is not a set-point attack")
    return cls.setpoint(p_u, dict(adv.params), generator)


# --- execution: measurements ------------------------------------------------------------------------

class Measurements:
    """The measurement attacks on one generator's signals, as they are taken in step by step
    (``take(k, t, delta, omega)`` -> what the liar passes on); keeps the past the attacks need
    (``past``: the newest frames, as deep as the deepest ``depth``; ``recorded`` and
    ``frozen`` by attack index). Outside every attack's window the values pass unchanged."""

    def __init__(self, attacks: tuple, seed: int, gen_index: int, dt: float):
        self.attacks, self.seed, self.gen_index, self.dt = attacks, seed, gen_index, dt
        self.classes = [attack_of(a) for a in attacks]
        depth = max([c.depth(dict(a.params)) for c, a in zip(self.classes, attacks)] or [0])
        self.past: deque = deque(maxlen=depth + 1)  # (delta, omega) of the last steps, newest last
        self.recorded: dict[int, list] = {}
        self.frozen: dict[int, tuple[float, float]] = {}
        self.lied = 0  # samples passed on false

    def take(self, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        self.past.append((delta, omega))
        for i, (cls, a) in enumerate(zip(self.classes, self.attacks)):
            cls.observe(self, i, a, k, t, delta, omega)
        for i, (cls, a) in enumerate(zip(self.classes, self.attacks)):
            if not a.active_at(t):
                cls.idle(self, i, a, k, t, delta, omega)
                continue
            delta, omega = cls.lie(self, i, a, k, t, delta, omega)
            self.lied += 1
        return delta, omega
