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
crash of its own and fails the run. A process *hangs* when it is stopped (state ``T``, a
SIGSTOP: a hung host) for ``STOPPED_S``; it is then killed (SIGKILL) and treated as dead.
The router also hangs when the orchestrator's own session has had no router for
``ROUTER_LOST_S`` (a router elsewhere, ``--connect``). A lost liveliness token is not taken
as a hang: a process that has closed its session may take seconds to exit on a loaded
machine, and the roles already carry a silent peer (the plant's step deadline, the
aggregator's round timeout). Scripted outages (the scenario's ``outages``) are the
experiment's own: they are never restarted or failed for while they last.
"""

from __future__ import annotations

import signal
from dataclasses import dataclass, field

MAX_RESTARTS = 3  # per process and phase
MAX_PHASE_RESTARTS = 2  # collect phase repeats
STOPPED_S = 3.0  # wall s in state T before a process counts as hung
ROUTER_LOST_S = 3.0  # wall s without a router session

FAIL, RESTART, RESTART_PHASE = "fail", "restart", "restart the phase"
POLICY = {
    "router": {"collect": FAIL, "train": FAIL, "execute": FAIL},
    "plant": {"collect": FAIL, "execute": FAIL},
    "center": {"collect": RESTART_PHASE, "execute": RESTART},
    "aggregator": {"train": RESTART, "execute": RESTART},
    "agent": {"collect": RESTART_PHASE, "train": RESTART, "execute": RESTART},
}
STOPPED_BY_SIGNAL = {128 + signal.SIGTERM, 128 + signal.SIGINT}


def role_kind(name: str) -> str:
    """``agent/G5`` -> ``agent``; other names are their own kind."""
    return name.split("/", 1)[0]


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


def proc_stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (the state letter first), or None
    if there is no such process."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def proc_state(pid: int) -> str | None:
    """The kernel's state letter of ``pid`` (``R``, ``S``, ``T`` stopped, ``Z``...), or None."""
    fields = proc_stat(pid)
    return fields[0] if fields else None


@dataclass
class Watchdog:
    """Hang detection from observations (wall s, monotonic): every poll, ``observe`` with each
    local process's state letter and whether the router session is up; it answers with the
    processes that hang now, each once, with a one-line reason (the router first)."""

    stopped_s: float = STOPPED_S
    router_lost_s: float = ROUTER_LOST_S
    stopped_since: dict[str, float] = field(default_factory=dict)
    router_lost_since: float | None = None
    reported: set[str] = field(default_factory=set)

    def started(self, name: str) -> None:
        """``name`` was (re)started or continued: forget what was seen of it before."""
        self.reported.discard(name)
        self.stopped_since.pop(name, None)

    def observe(self, now: float, states: dict[str, str | None], router_up: bool | None) -> list[tuple[str, str]]:
        """``states``: name -> state letter of each local process (the router's under
        ``router``); ``router_up``: the orchestrator's session has a router (None: unknown)."""
        hung: list[tuple[str, str]] = []
        if router_up is False:
            if self.router_lost_since is None:
                self.router_lost_since = now
            lost = now - self.router_lost_since
            if lost >= self.router_lost_s:
                hung.append(("router", f"unreachable: the orchestrator's session has had no router for {lost:.1f} s"))
        else:
            self.router_lost_since = None
        for name, state in states.items():
            if state != "T":
                self.stopped_since.pop(name, None)
                continue
            since = self.stopped_since.setdefault(name, now)
            if now - since >= self.stopped_s:
                hung.append((name, f"stopped (state T, e.g. SIGSTOP: a hung host) for {now - since:.1f} s"))
        hung.sort(key=lambda item: item[0] != "router")  # the router first: the others' silence follows from it
        fresh = [(n, why) for n, why in hung if n not in self.reported]
        self.reported.update(n for n, _ in fresh)
        return fresh
