"""The supervision of one phase of ``testbed up``: its child processes (``Group``) and the loop
that applies ``testbed.runs.supervision``'s policy to them (``Supervisor``).

Processes are started through a ``Launcher``, so that how a child comes to be (today a
``subprocess.Popen``: ``PopenLauncher``) is one small, replaceable piece, and the loop reads
the clock and the process table through a ``Machine``; tests pass fakes of both and drive the
policy without a process. Everything the loop tells the run (events, ``processes.json``) or
reads of it (the plant's time, the rounds done, the plant's reason) goes through
``RunHooks``: the orchestrator's ``Run`` wires them.

Every wait for a child is bounded (``KILL_WAIT_S`` after a SIGKILL): one that outlives it is
*unkillable*, named once and never waited for again (see docs/ARCHITECTURE.md,
"Supervision").
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from fedgrid.testbed.contracts.names import AGGREGATOR, PLANT, ROUTER, Phase
from fedgrid.testbed.contracts.outages import OutagePlan
from fedgrid.testbed.runs.observer import RunObserver
from fedgrid.testbed.runs.supervision import FAIL, MAX_RESTARTS, RESTART, Watchdog, died, exit_text, policy
from fedgrid.testbed.shells.forkserver import ForkServer, ForkServerError
from fedgrid.testbed.shells.freezer import frozen
from fedgrid.testbed.shells.procutil import KILL_WAIT_S, kill, proc_state, reap, signal_process, unkillable_line

STOP_GRACE_S = 3.0  # s a child gets to leave after SIGTERM before its SIGKILL
POLL_S = 0.05  # s between two looks of the supervision loop
FREEZER_POLL_S = 0.5  # s between looks at the processes' cgroup freezers (the rule's bound is STOPPED_S)


def log_name(role: str) -> str:
    return role.replace("/", "_") + ".log"


class Handle(Protocol):
    """A started child process; ``subprocess.Popen`` is one. ``poll`` and ``wait`` set
    ``returncode`` (negative: the signal that ended it); ``wait(timeout)`` raises
    ``subprocess.TimeoutExpired`` if the child is still there after ``timeout`` s. A child on
    another host (``runs.remote.RemoteHandle``) also has ``host`` and its own ``state()`` and
    ``frozen()``, as its launcher reads them there."""

    pid: int
    returncode: int | None

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...

    def send_signal(self, sig: int) -> None: ...


class Launcher(Protocol):
    """How a child process comes to be. ``start`` runs ``argv`` as the child ``name`` and
    returns at once with its ``Handle``; the child must:

    - write its stdout and stderr, appending, to ``log_path``, and read nothing (stdin
      ``/dev/null``);
    - run in a session of its own (Ctrl-C at the terminal reaches only the orchestrator);
    - have the launcher's environment plus ``env`` (which sets ``FEDGRID_PARENT_PID``, the
      orchestrator's PID: the child dies with it);
    - inherit the caller's file descriptors ``pass_fds`` under the same numbers (a secret's
      pipe, named on ``argv``), and no other; the caller closes them once ``start`` returns.
    """

    def start(self, name: str, argv: list[str], log_path: Path, env: dict[str, str],
              pass_fds: tuple[int, ...]) -> Handle: ...


class PopenLauncher:
    """Each child a ``subprocess.Popen`` of its own."""

    def start(self, name: str, argv: list[str], log_path: Path, env: dict[str, str],
              pass_fds: tuple[int, ...]) -> subprocess.Popen:
        with open(log_path, "ab") as log:
            return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True, env={**os.environ, **env}, pass_fds=pass_fds)


class ForkLauncher:
    """The roles forked from a preloaded fork server (``shells.forkserver``: milliseconds
    instead of a second of imports each); anything else, and everything once the server is
    gone, from scratch (``PopenLauncher``)."""

    NODE = ["-m", "fedgrid.testbed.shells.node"]

    def __init__(self, server: ForkServer):
        self.server, self.fallback = server, PopenLauncher()

    def start(self, name: str, argv: list[str], log_path: Path, env: dict[str, str],
              pass_fds: tuple[int, ...]) -> Handle:
        if self.server.alive and argv[1:3] == self.NODE:
            try:
                with open(log_path, "ab") as log:
                    return self.server.spawn(argv, log.fileno(), {**os.environ, **env, "FEDGRID_PARENT_PID":
                                                                  str(self.server.pid)}, pass_fds=pass_fds)
            except ForkServerError:
                pass  # it is gone (or refused): this child, and the next, from scratch
        return self.fallback.start(name, argv, log_path, env, pass_fds)


class Machine:
    """The clock (monotonic s) and the process table the supervision reads: this machine's."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def state(self, pid: int) -> str | None:
        """The kernel's state letter of ``pid`` (``R``, ``S``, ``D``, ``T``...), or None."""
        return proc_state(pid)

    def frozen(self, pid: int) -> bool:
        """Whether a cgroup freezer holds ``pid``."""
        return frozen(pid)


@dataclass
class Group:
    """The child processes of one run, by role name. No wait for a child is unbounded: one
    that outlives SIGKILL by ``KILL_WAIT_S`` (frozen, in state ``D``) is *unkillable*: it is
    named once (``stop_all``'s answer), left behind and never waited for again (its SIGKILL
    stays pending: it dies when it is thawed, and ``PR_SET_PDEATHSIG`` kills it if it
    outlives the orchestrator)."""

    log_dir: Path
    launcher: Launcher = field(default_factory=PopenLauncher)
    machine: Machine = field(default_factory=Machine)
    procs: dict[str, Handle] = field(default_factory=dict)
    exited: dict[str, int] = field(default_factory=dict)
    abandoned: list[Handle] = field(default_factory=list)  # replaced while they could not die
    unkillable: set[int] = field(default_factory=set)  # pids already reported

    def state(self, proc: Handle) -> str | None:
        """The kernel's state letter of a child: read here, or on its host by its launcher."""
        return proc.state() if hasattr(proc, "host") else self.machine.state(proc.pid)

    def frozen(self, proc: Handle) -> bool:
        """Whether a cgroup freezer holds a child (here, or on its host)."""
        return proc.frozen() if hasattr(proc, "host") else self.machine.frozen(proc.pid)

    def start(self, name: str, argv: list[str], secret: tuple[str, str] | None = None) -> Handle:
        """Start ``argv``; ``secret`` = (flag, text) hands ``text`` to the child through an
        inherited pipe, as ``flag FD`` (never on its command line or in its environment)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        old = self.procs.get(name)
        if old is not None and old.poll() is None:
            self.abandoned.append(old)  # it could not die: kept to be reaped if it ever does
        env = {"FEDGRID_PARENT_PID": str(os.getpid()), "PYTHONUNBUFFERED": "1"}
        pipe = None
        if secret is not None:
            pipe = os.pipe()
            os.write(pipe[1], secret[1].encode())  # well under a pipe's buffer: never blocks
            os.close(pipe[1])
            argv = [*argv, secret[0], str(pipe[0])]
        try:
            proc = self.launcher.start(name, argv, self.log_dir / log_name(name), env, (pipe[0],) if pipe else ())
        finally:
            if pipe is not None:
                os.close(pipe[0])
        self.procs[name] = proc
        return proc

    def poll(self) -> list[tuple[str, int]]:
        """Children that exited since the last call, with their return codes."""
        done = []
        for name, proc in self.procs.items():
            if name not in self.exited and proc.poll() is not None:
                self.exited[name] = proc.returncode
                done.append((name, proc.returncode))
        return done

    def alive(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is None and p.pid not in self.unkillable]

    def wait_all(self, timeout: float) -> None:
        end = self.machine.now() + timeout
        while self.alive() and self.machine.now() < end:
            self.machine.sleep(POLL_S)

    def kill(self, name: str) -> str | None:
        """SIGKILL ``name`` and wait at most KILL_WAIT_S; None once it is gone, else the one
        line that names it as unkillable (reported once)."""
        proc = self.procs[name]
        if kill(proc) is not None:
            return None
        self.unkillable.add(proc.pid)
        return unkillable_line(name, proc)

    def stop_all(self, grace: float = STOP_GRACE_S) -> list[tuple[str, str]]:
        """SIGTERM every live child (router last), then SIGKILL what is left after ``grace``;
        reap all within KILL_WAIT_S more. A paused child (SIGSTOP) is continued first, so that
        it can leave. Returns (name, line) for each child newly found unkillable."""
        for proc in self.procs.values():
            signal_process(proc, signal.SIGCONT)
        left: list[tuple[str, str]] = []
        for batch in ([n for n in self.procs if n != ROUTER], [n for n in self.procs if n == ROUTER]):
            live = [n for n in batch if self.procs[n].poll() is None and self.procs[n].pid not in self.unkillable]
            held = [n for n in live if self.frozen(self.procs[n])]  # it cannot act on SIGTERM: no grace
            for name in live:
                signal_process(self.procs[name], signal.SIGKILL if name in held else signal.SIGTERM)
            left += self._reap([n for n in live if n not in held], grace, held)
        for proc in self.abandoned:
            proc.poll()
        return left

    def _reap(self, names: list[str], grace: float, killed: list[str] = ()) -> list[tuple[str, str]]:
        end = self.machine.now() + grace
        late = [n for n in names if reap(self.procs[n], end - self.machine.now()) is None] + list(killed)
        for name in late:
            signal_process(self.procs[name], signal.SIGKILL)
        end = self.machine.now() + KILL_WAIT_S
        left = []
        for name in late:
            proc = self.procs[name]
            if reap(proc, end - self.machine.now()) is None:
                self.unkillable.add(proc.pid)
                left.append((name, unkillable_line(name, proc)))
        return left


class PhaseFailed(Exception):
    def __init__(self, code: int, reason: str):
        self.code, self.reason = code, reason
        super().__init__(reason)


class RestartPhase(Exception):
    """The phase must start again from its beginning (the policy's ``restart the phase``)."""


def _nothing(*args) -> None:
    return None


@dataclass
class RunHooks:
    """What a ``Supervisor`` tells the run and reads of it (each a no-op by default)."""

    event: Callable[[dict], None] = _nothing  # record an event (events.jsonl) and publish it
    publish_status: Callable[[], None] = _nothing  # the phase for observers (rate-limited by the callee)
    processes_changed: Callable[[], None] = _nothing  # a process was (re)started: processes.json
    left_behind: Callable[[str, str], None] = _nothing  # (name, line): a child outlived its SIGKILL
    router_up: Callable[[], bool | None] = _nothing  # the orchestrator's session has a router (None: no session)
    plant_t: Callable[[], float | None] = _nothing  # simulated s of the plant's latest telemetry
    sim_step: Callable[[], int | None] = _nothing  # the step of the plant's latest pdc frame
    sim_time: Callable[[], float | None] = _nothing  # its simulated time, s (what execution outages are timed by)
    rounds_done: Callable[[], int] = lambda: 0  # federated rounds completed so far
    plant_reason: Callable[[], str | None] = _nothing  # why the plant failed, from its result file


@dataclass
class Supervisor:
    """Supervises the processes of one phase (``group``) until its ``main`` role exits 0:
    scripted outages (``plan``), the watchdog's hangs, every other exit, each answered by the
    policy (restart, restart the phase: ``RestartPhase``, fail: ``PhaseFailed``). The
    restart of a process, for a death or a hang as for a scripted outage, is ``restart``.

    ``argv(name, resume)`` is a role's command line (``resume``: the aggregator's
    ``--resume``), ``secret(name)`` its (flag, credential) or None; ``router`` the embedded
    router's process (None: an external one, at ``router_at``)."""

    group: Group
    phase: str
    main: str
    argv: Callable[[str, bool], list[str]]
    secret: Callable[[str], tuple[str, str] | None] = _nothing
    watchdog: Watchdog = field(default_factory=Watchdog)
    plan: OutagePlan | None = None
    router: Handle | None = None
    router_at: str = ""
    hooks: RunHooks = field(default_factory=RunHooks)
    progress: RunObserver = field(default_factory=RunObserver)
    disturbed: list[str] = field(default_factory=list)  # unscripted deaths and hangs in collect or train
    restarts: dict[str, int] = field(default_factory=dict)  # per process, in this phase attempt
    held: set[str] = field(default_factory=set)  # the processes a cgroup freezer held at the last look
    held_at: float = float("-inf")  # monotonic s of that look

    @property
    def machine(self) -> Machine:
        return self.group.machine

    def start(self, name: str, resume: bool = False) -> Handle:
        """Start role ``name`` (the watchdog's clocks for it restart)."""
        proc = self.group.start(name, self.argv(name, resume), self.secret(name))
        self.watchdog.started(name, self.machine.now(), proc.pid)
        self.held.discard(name)  # what the freezer held was the process it replaces
        return proc

    def restart(self, name: str, t: float | None, step: int | None, **extra) -> str:
        """Start ``name`` again (the aggregator in training with ``--resume``: it continues
        after its last checkpointed round), rewrite ``processes.json`` and record the event
        ``process_restarted`` stamped ``t``, ``step`` and ``extra``. Returns its text."""
        resume = name == AGGREGATOR and self.phase == Phase.TRAIN
        self.group.exited.pop(name, None)
        self.start(name, resume)
        self.hooks.processes_changed()
        what = f"{name} restarted" + (" with --resume" if resume else "")
        if self.phase == Phase.TRAIN:  # a client rejoins the open round
            what += f": resumes at round {self.hooks.rounds_done() + 1}"
        self.hooks.event({"t": t, "step": step, "kind": "process_restarted", "what": what, "process": name,
                          "phase": self.phase, "wall_time": time.time(), **extra})
        return what

    def supervise(self) -> None:
        """Watch the phase's processes until ``main`` exits 0 (then return); apply the policy
        of ``testbed.runs.supervision`` to every other exit and to every hang. Raises
        PhaseFailed or RestartPhase."""
        group, phase, router = self.group, self.phase, self.router
        while True:
            self.apply_outages()
            self.hooks.publish_status()
            if router is not None and router.poll() is not None:
                raise PhaseFailed(1, f"the Zenoh router exited ({exit_text(router.returncode)}; see logs/router.log)")
            now = self.machine.now()
            scripted = set(self.plan.paused()) if self.plan is not None else set()
            watched = {n: p for n, p in group.procs.items() if p.poll() is None and n not in scripted}
            if router is not None:
                watched[ROUTER] = router
            states = {n: group.state(p) for n, p in watched.items()}
            if now - self.held_at >= FREEZER_POLL_S:  # ~0.5 ms a process: not every poll
                self.held, self.held_at = {n for n, p in watched.items() if group.frozen(p)}, now
            hung = self.watchdog.observe(now, states, self.hooks.router_up(), phase, self.held & watched.keys())
            for name, why in hung:
                if name == ROUTER:
                    where = "" if router is not None else f" at {self.router_at}"
                    self.hooks.event({"t": self._plant_t(), "step": None, "kind": "process_hung",
                                      "what": f"router is {why}", "process": ROUTER, "phase": phase,
                                      "wall_time": time.time()})
                    raise PhaseFailed(1, f"the Zenoh router{where} is {why}")
            for name, rc in group.poll():
                if self.plan is not None and self.plan.is_down(name) and rc < 0:
                    continue  # the scripted outage itself (recorded as process_killed)
                if name == self.main and rc == 0:
                    lost = self.router_trouble()
                    if lost:  # the phase ran without its bus at the end: its result is not the scenario's
                        raise PhaseFailed(1, f"the Zenoh router {lost} when the {name} finished the {phase} phase")
                    self.progress.tick(force=True)
                    return
                if rc == 0:
                    continue  # a role leaves with 0 only when told to (end of run)
                if not died(rc):
                    if name == PLANT:
                        raise PhaseFailed(1, f"the plant exited with code {rc}: "
                                             f"{self.hooks.plant_reason() or 'see logs/plant.log'}")
                    raise PhaseFailed(1, f"{name} crashed with exit code {rc} (see {group.log_dir / log_name(name)})")
                self.after_death(name, f"was {exit_text(rc)}", returncode=rc)
            for name, why in hung:
                proc = group.procs.get(name)
                if proc is None or proc.poll() is not None:
                    continue
                line = group.kill(name)
                group.exited[name] = proc.returncode if line is None else -signal.SIGKILL
                how = f"is {why}; killed (SIGKILL)"
                if line is not None:
                    how += (f", but it did not die within {KILL_WAIT_S:.0f} s (pid {proc.pid}, "
                            f"state {group.state(proc)})")
                    self.hooks.left_behind(name, line)
                self.after_death(name, how, kind="process_hung")
            self.progress.tick()
            self.machine.sleep(POLL_S)

    def after_death(self, name: str, how: str, kind: str = "process_exit", returncode: int | None = None) -> None:
        """The policy for a process of the phase that died or was killed as hung."""
        phase = self.phase
        action = policy(name, phase)
        what = f"{name} {how}"
        if phase in (Phase.COLLECT, Phase.TRAIN):
            self.disturbed.append(what)
        t_sim = self._plant_t()
        ev = {"t": t_sim, "step": None, "kind": kind, "what": what, "process": name, "phase": phase,
              "wall_time": time.time(), **({"returncode": returncode} if returncode is not None else {})}
        if action != RESTART:
            self.hooks.event(ev)
            if action == FAIL:
                raise PhaseFailed(1, f"the {'Zenoh router' if name == 'router' else name} {how} in the {phase} phase")
            raise RestartPhase(what)
        n = self.restarts.get(name, 0)
        if n >= MAX_RESTARTS:
            if name == self.main:
                raise PhaseFailed(1, f"{what}, and it was already restarted {n} times in the {phase} phase")
            self.hooks.event({**ev, "what": what + f"; restarted {n} times already: the run goes on without it"})
            self.progress.say(ev["what"] + f"; restarted {n} times already: the run goes on without it")
            return
        self.restarts[name] = n + 1
        self.hooks.event(ev)
        again = self.restart(name, t_sim, None)
        self.progress.say(f"{what}; {again}")

    def apply_outages(self) -> None:
        """Carry out the scripted outages that are due (``testbed.contracts.outages``)."""
        plan, phase, group = self.plan, self.phase, self.group
        if plan is None or not any(o.phase == phase for o in plan.outages):
            return
        execute, train = phase == Phase.EXECUTE, phase == Phase.TRAIN
        t = self.hooks.sim_time() if execute else None
        for action in plan.due(phase, t, self.hooks.rounds_done() if train else None, self.machine.now()):
            name, proc = action.process, group.procs.get(action.process)
            if proc is None:
                continue  # not started in this phase
            t_now = self.hooks.sim_time() if execute else None
            step = self.hooks.sim_step() if execute else None
            if action.do == "restart":
                if reap(proc, KILL_WAIT_S) is None:  # killed by the plan, but it cannot die (frozen)
                    group.unkillable.add(proc.pid)
                    self.hooks.left_behind(name, unkillable_line(name, proc))
                what = self.restart(name, t_now, step, **({"round": self.hooks.rounds_done()} if train else {}))
                self.progress.say(what)
                continue
            if action.do == "kill":
                signal_process(proc, signal.SIGKILL)
                kind, what = "process_killed", f"{name} killed (SIGKILL): {action.outage.describe()}"
            elif action.do == "stop":
                signal_process(proc, signal.SIGSTOP)
                kind, what = "process_paused", f"{name} paused (SIGSTOP): {action.outage.describe()}"
            else:  # cont
                signal_process(proc, signal.SIGCONT)
                self.watchdog.started(name, self.machine.now(), proc.pid)  # not silent since the pause: it was paused
                kind, what = "process_resumed", f"{name} resumed (SIGCONT)"
            self.hooks.event({"t": t_now, "step": step, "kind": kind, "what": what, "process": name, "phase": phase,
                              "wall_time": time.time(), **({"round": self.hooks.rounds_done()} if train else {})})
            self.progress.say(what)

    def router_trouble(self) -> str | None:
        """Why the router cannot be trusted right now (unreachable, stopped, frozen), or None."""
        if self.hooks.router_up() is False:
            return "was unreachable (the orchestrator's session had no router)"
        router = self.router
        if router is not None and router.poll() is None:
            if self.machine.state(router.pid) == "T":
                return "was stopped (state T)"
            if self.machine.frozen(router.pid):
                return "was frozen by a cgroup freezer"
        return None

    def _plant_t(self) -> float | None:
        return self.hooks.plant_t() if self.phase == Phase.EXECUTE else None
