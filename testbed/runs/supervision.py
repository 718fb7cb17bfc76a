"""What ``testbed up`` does when a process of its group dies or hangs (pure: no process is
touched here): the restart policy, one table for every role and phase, and the watchdog
that tells a hung process from a busy or starting one.

| role | collect | train | execute |
| --- | --- | --- | --- |
| router | fail | fail | fail |
| plant | fail | - | fail |
| center | restart the phase | - | restart |
| aggregator | - | restart (``--resume``) | restart |
| agent Gi | restart the phase | restart | restart |

- ``fail``: the run ends, exit 1, with a one-line reason that names the process.
- ``restart``: the process is started again (the aggregator in training with ``--resume``:
  it continues after its last checkpointed round; an agent with its recorded data, fetching
  the open round's model; in execution an agent or the center fetches the model and the
  breaker state and acts again). While it is down the run carries the outage: the plant
  gives its ESS set-point 0 (or G1 its fallback), the rounds go on without the client. At
  most ``MAX_RESTARTS`` per process and phase; after that an agent or the center stays down
  and the run goes on, while the aggregator in training (the phase cannot end without it)
  fails the run.
- ``restart the phase``: the collection starts again from its beginning, every process of
  it (a training data set cut short is worth nothing, and the collection is deterministic,
  so a repeat records the same data), at most ``MAX_PHASE_RESTARTS`` times.

A process *dies* when it exits by a signal (a negative return code) or with 128 + SIGTERM
or SIGINT (a node that caught the signal and left cleanly). Any other non-zero exit is a
crash of its own and fails the run.

A process *hangs* when it shows no progress, whatever its state (``Watchdog``):

| rule | bound (wall s) | catches |
| --- | --- | --- |
| state ``T`` (SIGSTOP) or held by a cgroup freezer | ``STOPPED_S`` = 3 | a paused process or container (``docker pause``: state ``D`` under cgroup v1, ``S`` under v2) |
| no heartbeat since its last one | ``SILENT_S`` = 10 | a frozen, deadlocked (``S``) or spinning (``R``) process, or one stuck in the kernel (``D``) |
| no first heartbeat since it was started | ``START_S`` = 60 | the same during start-up (imports, numba, the role's build, the session) |
| the orchestrator's session has had no router | ``ROUTER_LOST_S`` = 3 | a dead, paused, frozen or deadlocked router, or an external one unreachable |
| every supervised process silent for its bound at once | as above | a router that holds its sessions but routes nothing: it is blamed, not the others |

The heartbeat is each node's telemetry (``testbed node``, every 0.5 s, with its ``pid`` and a
``beat`` counter), sent by its main loop and from within a long handler (an FL client's
local training beats after every mini-batch): it stops exactly when the main thread stops
making progress. A process waited on by design keeps beating while it waits (the plant
waiting on an agent's action, the agents on the plant, the aggregator on its clients), so a
silence is blamed on the process that stopped, never on its peers. While the router is
unreachable no heartbeat is judged (none can arrive); when it is back every clock restarts.
A hung process is killed (SIGKILL) and treated as dead. A lost liveliness token is not taken
as a hang: a process that has closed its session may take seconds to exit on a loaded
machine, and the roles already carry a silent peer (the plant's step deadline, the
aggregator's round timeout). Scripted outages (the scenario's ``outages``) are the
experiment's own: they are never restarted or failed for while they last.
"""

from __future__ import annotations

import signal
from dataclasses import dataclass, field

from fedgrid.testbed.contracts.names import AGENT, AGGREGATOR, CENTER, PLANT, ROUTER, Phase, gen_of

MAX_RESTARTS = 3  # per process and phase
MAX_PHASE_RESTARTS = 2  # collect phase repeats
STOPPED_S = 3.0  # wall s in state T, or frozen by a cgroup freezer, before a process counts as hung
ROUTER_LOST_S = 3.0  # wall s without a router session
# Wall s without a heartbeat before a process that has beaten counts as hung: 20 periods of
# the nodes' telemetry (0.5 s), one bound for every role and phase (none measured needs
# another). The longest silence of a healthy process measured on this 2-core machine beside
# two CPU hogs is in docs/ARCHITECTURE.md ("Supervision"); no handler of a role legitimately
# blocks its loop for long (local training beats per mini-batch; first-use costs are paid in
# ``Role.warm_up``, before the loop).
SILENT_S = 10.0
START_S = 60.0  # wall s from a (re)start to the first heartbeat: imports, numba (its kernels compiled or loaded from the cache), the role's build

FAIL, RESTART, RESTART_PHASE = "fail", "restart", "restart the phase"
POLICY = {
    ROUTER: {Phase.COLLECT: FAIL, Phase.TRAIN: FAIL, Phase.EXECUTE: FAIL},
    PLANT: {Phase.COLLECT: FAIL, Phase.EXECUTE: FAIL},
    CENTER: {Phase.COLLECT: RESTART_PHASE, Phase.EXECUTE: RESTART},
    AGGREGATOR: {Phase.TRAIN: RESTART, Phase.EXECUTE: RESTART},
    AGENT: {Phase.COLLECT: RESTART_PHASE, Phase.TRAIN: RESTART, Phase.EXECUTE: RESTART},
}
STOPPED_BY_SIGNAL = {128 + signal.SIGTERM, 128 + signal.SIGINT}


def role_kind(name: str) -> str:
    """``agent/G5`` -> ``agent``; other names are their own kind."""
    return AGENT if gen_of(name) is not None else name


def policy(name: str, phase: str) -> str:
    """What the orchestrator does when ``name`` dies or hangs in ``phase`` (the table above)."""
    return POLICY[role_kind(name)].get(phase, FAIL)


def died(returncode: int) -> bool:
    """Whether an exit code means "ended by a signal" (not a crash of its own, not done)."""
    return returncode < 0 or returncode in STOPPED_BY_SIGNAL


def exit_text(returncode: int) -> str:
    """``killed by SIGKILL``, ``stopped by SIGTERM`` or ``exit code 3``."""
    if returncode < 0:
        return f"killed by {signal.Signals(-returncode).name}"
    if returncode in STOPPED_BY_SIGNAL:
        return f"stopped by {signal.Signals(returncode - 128).name}"
    return f"exit code {returncode}"


@dataclass
class Watchdog:
    """Hang detection from observations (wall s, monotonic; see the table above). The
    orchestrator tells it when a process starts (``started``) and each heartbeat it hears
    (``heard``, from any thread); every poll, ``observe`` with each local process's state
    letter, which of them a cgroup freezer holds, and whether its session has a router; it
    answers with the processes that hang now, each once, with a one-line reason (the router
    first). ``gaps`` keeps, per process, the longest silence between two heartbeats seen, and
    ``firsts`` the longest time from a (re)start to its first heartbeat."""

    stopped_s: float = STOPPED_S
    router_lost_s: float = ROUTER_LOST_S
    silent_s: float = SILENT_S
    start_s: float = START_S
    stopped_since: dict[str, float] = field(default_factory=dict)
    started_at: dict[str, float] = field(default_factory=dict)
    pids: dict[str, int | None] = field(default_factory=dict)
    heard_at: dict[str, float] = field(default_factory=dict)
    beats: dict[str, int] = field(default_factory=dict)
    gaps: dict[str, float] = field(default_factory=dict)
    firsts: dict[str, float] = field(default_factory=dict)  # the longest (re)start to first heartbeat, wall s
    router_lost_since: float | None = None
    reported: set[str] = field(default_factory=set)

    def started(self, name: str, now: float, pid: int | None = None) -> None:
        """``name`` was (re)started (as ``pid``) or continued: forget what was seen of it before."""
        self.reported.discard(name)
        self.stopped_since.pop(name, None)
        self.heard_at.pop(name, None)
        self.started_at[name] = now
        self.pids[name] = pid

    def heard(self, name: str, pid: int | None, now: float, phase: str | None = None) -> None:
        """A heartbeat of ``name`` from ``pid`` (one of an earlier process of that name is
        ignored); ``beats`` and ``gaps`` count it under ``<phase>/<name>`` if a phase is given."""
        expected = self.pids.get(name)
        if expected is not None and pid is not None and pid != expected:
            return
        last = self.heard_at.get(name)
        label = f"{phase}/{name}" if phase else name
        if last is not None:
            self.gaps[label] = max(self.gaps.get(label, 0.0), now - last)
        elif name in self.started_at:
            self.firsts[label] = max(self.firsts.get(label, 0.0), now - self.started_at[name])
        self.heard_at[name] = now
        self.beats[label] = self.beats.get(label, 0) + 1

    def observe(self, now: float, states: dict[str, str | None], router_up: bool | None, phase: str = Phase.EXECUTE,
                frozen: frozenset[str] | set[str] = frozenset()) -> list[tuple[str, str]]:
        """``states``: name -> state letter of each local process to judge (the router's under
        ``router``); ``frozen``: those a cgroup freezer holds; ``router_up``: the
        orchestrator's session has a router (None: unknown)."""
        hung: list[tuple[str, str]] = []
        if router_up is False:
            if self.router_lost_since is None:
                self.router_lost_since = now
            lost = now - self.router_lost_since
            if lost >= self.router_lost_s:
                hung.append((ROUTER, f"unreachable: the orchestrator's session has had no router for {lost:.1f} s"))
        elif self.router_lost_since is not None:
            self.router_lost_since = None
            for name in self.heard_at:  # nothing could be heard meanwhile: every clock restarts
                self.heard_at[name] = now
        for name, state in states.items():
            held = "T" if state == "T" else "frozen" if name in frozen else None
            if held is None:
                self.stopped_since.pop(name, None)
                continue
            since = self.stopped_since.setdefault(name, now)
            if now - since >= self.stopped_s:
                what = ("stopped (state T, e.g. SIGSTOP: a hung host)" if held == "T" else
                        f"frozen by a cgroup freezer (state {state}, e.g. docker pause)")
                hung.append((name, f"{what} for {now - since:.1f} s"))
        if router_up is not False:
            hung += self._silent(now, phase, {n: s for n, s in states.items() if n != ROUTER})
        hung.sort(key=lambda item: item[0] != ROUTER)  # the router first: the others' silence follows from it
        fresh, seen = [], set()
        for n, why in hung:
            if n not in self.reported and n not in seen:
                fresh.append((n, why))
                seen.add(n)
        self.reported.update(seen)
        return fresh

    def _silent(self, now: float, phase: str, states: dict[str, str | None]) -> list[tuple[str, str]]:
        """The heartbeat rules; all of them silent at once blames the router instead."""
        silent: list[tuple[str, str]] = []
        for name, state in states.items():
            last = self.heard_at.get(name)
            if last is None:
                since = now - self.started_at.get(name, now)
                if since >= self.start_s:
                    silent.append((name, f"silent: no heartbeat within {since:.1f} s of its start (state {state})"))
                continue
            quiet, bound = now - last, self.silent_s
            if quiet >= bound:
                silent.append((name, f"silent: no heartbeat for {quiet:.1f} s (bound {bound:.0f} s; state {state}: "
                                     f"{STATE_WORDS.get(state or '', 'not making progress')})"))
        beating = [n for n in states if n in self.heard_at]
        if len(beating) >= 2 and all(any(n == s for s, _ in silent) for n in beating):
            quiet = min(now - self.heard_at[n] for n in beating)
            return [(ROUTER, f"routing nothing: no process of the group has been heard for {quiet:.1f} s")]
        return silent


STATE_WORDS = {"S": "asleep, e.g. deadlocked", "R": "running, e.g. spinning", "D": "blocked in the kernel or frozen",
               "T": "stopped"}
