"""The orchestrator's side of roles on other hosts: a ``Launcher`` that starts them through
their host's launcher (``testbed host``, ``testbed.runs.host``) and handles that stand for
their processes there.

``RemoteLauncher.start`` starts a local role with the local launcher it wraps, and a remote
one by a ``launch`` message to the launcher that serves it (``launch/host/<name>``), waiting
(bounded) for a launcher to serve it and for its report that the process runs. A
``RemoteHandle`` is that process as ``supervisor.Group`` and the ``Supervisor`` see every
child: ``poll``/``wait`` read the launcher's reports (``launched/host/<name>``), and
``send_signal`` asks the launcher to send it; ``state``/``frozen`` are the kernel state and
the freezer as the launcher read them on its host (the supervision's hang rules need both).
A launcher that leaves the bus takes its processes with it (they die with it): each of its
handles then ends as if killed (``LOST_RC``); so does the restart of a role no launcher
serves any more (the orchestrator waits for a launcher only before a role's first start).
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.names import HOST_PREFIX, ORCHESTRATOR
from fedgrid.testbed.contracts.protocol import key
from fedgrid.testbed.runs.supervisor import Handle, Launcher
from fedgrid.testbed.shells.pacing import PacedPublisher, Pacer

HOST_WAIT_S = 300.0  # s the orchestrator waits for a launcher to serve a remote role
START_WAIT_S = 20.0  # s it waits for a launcher's report that the process it asked for runs
LOST_RC = -signal.SIGKILL  # what a process of a launcher that left the bus ended with, for the supervision
POLL_S = 0.02


class RemoteError(RuntimeError):
    """No launcher serves a remote role (one line: what to run, where)."""


@dataclass
class _Launcher:
    """What the orchestrator knows of one launcher: its last report, and whether it is on the bus."""

    user: str
    serves: tuple[str, ...] = ()
    served: int = 0
    children: dict = field(default_factory=dict)
    alive: bool = True


class RemoteHandle:
    """A remote role's process, through its launcher's reports (``supervisor.Handle``)."""

    def __init__(self, launcher: RemoteLauncher, host: str, name: str, serial: int, pid: int):
        self.launcher, self.host, self.name, self.serial, self.pid = launcher, host, name, serial, pid
        self.returncode: int | None = None

    def _child(self) -> dict | None:
        return self.launcher.child(self.host, self.name, self.serial)

    def poll(self) -> int | None:
        if self.returncode is None:
            child = self._child()
            if child is None:  # its launcher left the bus, or replaced it
                self.returncode = LOST_RC
            elif child["rc"] is not None:
                self.returncode = child["rc"]
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if end is not None and time.monotonic() >= end:
                raise subprocess.TimeoutExpired(f"{self.host}:{self.name}", timeout)
            time.sleep(POLL_S)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            self.launcher.signal(self.host, self.name, int(sig))

    def state(self) -> str | None:
        """The kernel's state letter of the process on its host, or None once it is gone."""
        child = self._child()
        return child["state"] or None if child is not None and child["rc"] is None else None

    def frozen(self) -> bool:
        child = self._child()
        return bool(child and child["rc"] is None and child["frozen"])

    def __repr__(self) -> str:
        return f"RemoteHandle({self.name} on {self.host}, pid {self.pid})"


class RemoteLauncher:
    """Starts ``remote`` roles through the run's launchers on ``session`` (the orchestrator's
    Zenoh session), every other one with ``local``. ``scenario_text`` is the resolved
    scenario (what a launcher's roles load); ``say`` prints one line (what to run, once)."""

    def __init__(self, session, run_id: str, remote: tuple[str, ...], scenario_text: str, local: Launcher,
                 say=lambda line: None, hint: str = ""):
        import zenoh

        self.session, self.run_id, self.remote, self.local = session, run_id, frozenset(remote), local
        self.scenario_text, self.say, self.hint = scenario_text, say, hint
        self.hosts: dict[str, _Launcher] = {}
        self.serial = 0
        self.seq = 0
        self.started: set[str] = set()  # the remote roles started once
        self.cond = threading.Condition()
        self.publishers: dict[str, PacedPublisher] = {}
        self.pacer = Pacer()  # launch/<host> is capped at the router: never two closer than it lets through
        self._block = zenoh.CongestionControl.BLOCK
        self.subs = [session.declare_subscriber(key(run_id, "launched/host/*"), self._on_report),
                     session.liveliness().declare_subscriber(key(run_id, f"alive/{HOST_PREFIX}*"), self._on_alive,
                                                             history=True)]

    # --- what the launchers say -----------------------------------------------------------------

    def _on_report(self, sample) -> None:
        try:
            msg = wire.decode(sample.payload.to_bytes(), frozenset({"launched"}))
        except wire.DecodeError:
            return
        user = str(sample.key_expr)[len(key(self.run_id, "launched/")):]
        if msg.src != user:
            return
        with self.cond:
            h = self.hosts.setdefault(user, _Launcher(user))
            h.serves, h.served, h.children, h.alive = tuple(msg.body["serves"]), msg.body["served"], \
                msg.body["children"], True
            self.cond.notify_all()

    def _on_alive(self, sample) -> None:
        import zenoh

        user = str(sample.key_expr)[len(key(self.run_id, "alive/")):]
        with self.cond:
            h = self.hosts.setdefault(user, _Launcher(user))
            h.alive = sample.kind == zenoh.SampleKind.PUT
            if not h.alive:
                h.serves = ()
            self.cond.notify_all()

    def child(self, host: str, name: str, serial: int) -> dict | None:
        """The launcher's last report of the process of ``name`` that launch ``serial``
        started (one not reported yet counts as running); None if the launcher left the bus,
        refused that launch or has since started another process of ``name``."""
        with self.cond:
            h = self.hosts.get(host)
            if h is None or not h.alive:
                return None
            c = h.children.get(name)
            if c is not None and c["serial"] == serial:
                return c
            if (c is not None and c["serial"] > serial) or h.served >= serial:
                return None
            return {"rc": None, "state": "", "frozen": False}

    def serving(self) -> dict[str, str]:
        """role -> the launcher that serves it, of those on the bus now."""
        with self.cond:
            return {r: h.user for h in self.hosts.values() if h.alive for r in h.serves}

    # --- what the orchestrator asks -------------------------------------------------------------

    def start(self, name: str, argv: list[str], log_path: Path, env: dict[str, str],
              pass_fds: tuple[int, ...]) -> Handle:
        if name not in self.remote:
            return self.local.start(name, argv, log_path, env, pass_fds)
        host = self._host_of(name)
        if host is None:  # a restart, its launcher gone: a process lost at once (the supervision must not wait)
            self.say(f"{name}: no launcher serves it now")
            return self._lost("", name, 0)
        with self.cond:
            self.serial += 1
            serial = self.serial
            self.started.add(name)
        self._send(host, {"op": "start", "serial": serial, "role": name, "phase": _opt(argv, "--phase", "execute"),
                          "training_run": int(_opt(argv, "--training-run", "0")), "clock": _opt(argv, "--clock", ""),
                          "signal": 0, "scenario": self.scenario_text})
        end = time.monotonic() + START_WAIT_S
        with self.cond:
            while True:
                h = self.hosts[host]
                c = h.children.get(name)
                if c is not None and c["serial"] == serial:
                    return RemoteHandle(self, host, name, serial, c["pid"])
                left = end - time.monotonic()
                if not h.alive or h.served >= serial or left <= 0:
                    break
                self.cond.wait(min(left, 0.5))
        why = "left the bus" if not self.hosts[host].alive else \
            "refused it (see its log)" if self.hosts[host].served >= serial else f"did not start it within {START_WAIT_S:.0f} s"
        self.say(f"{name}: its launcher {host} {why}")
        return self._lost(host, name, serial)

    def _lost(self, host: str, name: str, serial: int) -> RemoteHandle:
        """A process that never ran there: ended as killed (``LOST_RC``), no PID."""
        lost = RemoteHandle(self, host, name, serial, -1)
        lost.returncode = LOST_RC
        return lost

    def _host_of(self, name: str) -> str | None:
        """The launcher serving ``name``: waited for (at most HOST_WAIT_S) before the role's
        first start, not for a restart (None then if none serves it now)."""
        end = time.monotonic() + HOST_WAIT_S
        told = False
        with self.cond:
            while True:
                for h in self.hosts.values():
                    if h.alive and name in h.serves:
                        return h.user
                if name in self.started:
                    return None
                left = end - time.monotonic()
                if left <= 0:
                    raise RemoteError(f"no launcher served {name} within {HOST_WAIT_S:.0f} s: on its host run "
                                      f"testbed host NAME --roles {name},... {self.hint}")
                if not told:
                    self.cond.release()
                    try:
                        self.say(f"waiting for a launcher serving {', '.join(sorted(self.remote))}: on their host run\n"
                                 f"  testbed host NAME --roles ROLE,... {self.hint}")
                    finally:
                        self.cond.acquire()
                    told = True
                self.cond.wait(min(left, 0.5))

    def signal(self, host: str, name: str, sig: int) -> None:
        with self.cond:
            self.serial += 1
            serial = self.serial
        self._send(host, {"op": "signal", "serial": serial, "role": name, "phase": "execute", "training_run": 0,
                          "clock": "", "signal": sig, "scenario": ""})

    def _send(self, host: str, body: dict) -> None:
        pub = self.publishers.get(host)
        if pub is None:
            pub = self.publishers[host] = PacedPublisher(
                self.session.declare_publisher(key(self.run_id, f"launch/{host}"), congestion_control=self._block),
                f"launch/{host}", self.pacer)
        self.seq += 1
        pub.put(wire.encode("launch", ORCHESTRATOR, self.seq, None, None, body))

    def close(self) -> None:
        for sub in self.subs:
            try:
                sub.undeclare()
            except Exception:  # a closed session
                pass


def _opt(argv: list[str], flag: str, default: str) -> str:
    """The value after ``flag`` on a role's command line (``Run.argv``), or ``default``."""
    return argv[argv.index(flag) + 1] if flag in argv else default
