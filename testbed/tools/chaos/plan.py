"""The plan of ``testbed chaos`` (pure): from the seed, which signals reach which process of
the group in which phase, and when.

Trial ``index`` (1..N) draws from its own ``random.Random(f"{seed}:{index}")`` a phase, then
``per_trial`` shots: a victim (the router or a role of the phase, filtered by ``--roles``),
a signal and a moment, a fraction in [0, 0.9) of the phase's baseline duration; so
``--seed S --trial I`` replays trial I (the same phase, victims, signals and fractions; the
moments in seconds scale with the replay's own baseline). The baseline (trial 0) also gives
the bound every trial must end within (``hang_bound``).
"""

from __future__ import annotations

import fnmatch
import random
import signal
from dataclasses import dataclass

from fedgrid.testbed.contracts.names import ROUTER
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.runs.run_metrics import generator_runs
from fedgrid.testbed.shells.phase_roles import phase_roles, phases
from fedgrid.testbed.shells.procutil import DEADLOCK_SIGNAL, SPIN_SIGNAL

FREEZE = "freeze"  # not a signal: the cgroup freezer
SIGNALS = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP, "term": signal.SIGTERM, FREEZE: None,
           "deadlock": DEADLOCK_SIGNAL, "spin": SPIN_SIGNAL}
DEFAULT_SIGNALS = ("kill", "stop", "term")
MOMENT_FRACTION = 0.9  # a shot lands in the first 90 % of its phase's baseline duration


class ChaosError(ValueError):
    """Bad arguments (one line; the command exits 2)."""


@dataclass(frozen=True)
class Shot:
    """One signal: ``moment`` seconds after its phase began."""

    victim: str
    signal: str
    moment: float


@dataclass(frozen=True)
class Trial:
    """Trial ``index`` (1..N): its phase and its shots, sorted by moment."""

    index: int
    phase: str
    shots: tuple[Shot, ...]


def parse_signals(text: str | None) -> tuple[str, ...]:
    """A comma-separated subset of ``SIGNALS`` (default ``kill,stop,term``) as a tuple;
    ChaosError otherwise."""
    names = tuple(s.strip() for s in (text or ",".join(DEFAULT_SIGNALS)).split(",") if s.strip())
    bad = [s for s in names if s not in SIGNALS]
    if bad or not names:
        raise ChaosError(f"--signals: expected a comma-separated subset of {','.join(SIGNALS)}, found {text!r}")
    return tuple(dict.fromkeys(names))


def victims_by_phase(scenario: Scenario, roles: str | None = None,
                     only_phases: str | None = None) -> dict[str, tuple[str, ...]]:
    """Per phase of ``scenario`` (those in the comma-separated ``only_phases``, all if None),
    the processes a trial may signal: the router and the phase's roles, those matching one of
    the comma-separated shell patterns ``roles`` (all if None). Phases left without a victim
    are left out; ChaosError if none is left."""

    patterns = [p.strip() for p in (roles or "*").split(",") if p.strip()]
    wanted = [p.strip() for p in (only_phases or ",".join(phases(scenario))).split(",") if p.strip()]
    unknown = [p for p in wanted if p not in phases(scenario)]
    if unknown:
        raise ChaosError(f"--phases: {', '.join(unknown)} not among the phases of {scenario.name} "
                         f"({', '.join(phases(scenario))})")
    out = {}
    for phase in [p for p in phases(scenario) if p in wanted]:
        names = tuple(n for n in (ROUTER, *phase_roles(phase, scenario))
                      if any(fnmatch.fnmatchcase(n, p) for p in patterns))
        if names:
            out[phase] = names
    if not out:
        raise ChaosError(f"--roles {roles!r} matches no process of {scenario.name} "
                         f"(router, plant, center, aggregator, agent/<gen> of "
                         f"{generator_runs(scenario.agents, scenario.generators)})")
    return out


def plan_trial(seed: int, index: int, phases: tuple[str, ...], durations: dict[str, float],
               roles_by_phase: dict[str, tuple[str, ...]], signals: tuple[str, ...], per_trial: int = 1) -> Trial:
    """Trial ``index`` drawn from its own ``random.Random(f"{seed}:{index}")``: a phase among
    ``phases`` that has victims, then ``per_trial`` shots, each a victim of that phase, a
    signal and a moment uniform in [0, 0.9 * durations[phase]) seconds."""
    rng = random.Random(f"{seed}:{index}")
    phase = rng.choice([p for p in phases if roles_by_phase.get(p)])
    shots = []
    for _ in range(per_trial):
        victim = rng.choice(roles_by_phase[phase])
        sig = rng.choice(signals)
        shots.append(Shot(victim, sig, rng.random() * MOMENT_FRACTION * durations[phase]))
    return Trial(index, phase, tuple(sorted(shots, key=lambda s: s.moment)))


def plan_trials(seed: int, n: int, phases: tuple[str, ...], durations: dict[str, float],
                roles_by_phase: dict[str, tuple[str, ...]], signals: tuple[str, ...], per_trial: int = 1) -> list[Trial]:
    """Trials 1..n (see ``plan_trial``; each independent of the others)."""
    return [plan_trial(seed, i, phases, durations, roles_by_phase, signals, per_trial) for i in range(1, n + 1)]


def hang_bound(w0: float, scenario: Scenario) -> float:
    """The longest a trial may take, in seconds:
    ``2 * W0 + runtime.start_timeout_s + (federation.round_timeout_s if training else 0) + 30``,
    W0 the baseline's wall time (a restart may cost a start-up, a lost update a round timeout)."""
    rounds = scenario.federation.round_timeout_s if scenario.training is not None else 0.0
    return 2 * w0 + scenario.runtime.start_timeout_s + rounds + 30.0


def phase_durations(starts: dict[str, float], end: float) -> dict[str, float]:
    """Seconds of each phase: from its start (``starts``, seconds after the command began) to
    the next phase's start, or ``end``."""
    order = sorted(starts, key=starts.get)
    return {p: (starts[order[i + 1]] if i + 1 < len(order) else end) - starts[p] for i, p in enumerate(order)}
