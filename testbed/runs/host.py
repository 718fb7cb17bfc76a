"""``testbed host NAME --roles R,...``: the launcher of a run's roles on another host.

A run split across hosts has, on every host but the orchestrator's, one launcher: a
process signed in as ``host/<NAME>`` (its credential from ``testbed router-config ...
--hosts NAME``) that starts, signals and reports the roles it serves, as the orchestrator
asks over the bus (``launch/host/<NAME>``; ``testbed.runs.remote`` is the orchestrator's
side). So a remote role takes part in every phase, training included, restarts and outages
included, and the orchestrator supervises it as it does a local one: by its heartbeats
(its own telemetry) and by what the launcher reports of its process (``launched/host/<NAME>``,
five times a second and on every change: PID, exit code, kernel state, cgroup freezer).

The launcher is a ``Role`` run by the Zenoh shell (``shells.node.ZenohShell``: the same
validation, heartbeat and liveliness as every role); its actions are processes, started
from scratch (``supervisor.PopenLauncher``) in a session of their own, each dying with the
launcher (``FEDGRID_PARENT_PID``), each handed its credential through a pipe. Its run
directory (``--out``) holds what its roles leave there: their logs (``logs/``, as under
``testbed up``), the resolved scenario the orchestrator sent (``scenario.yaml``), and the
agents' recordings (``training/data/<Gi>.npz``, kept per training run and merged as the
orchestrator does its own: ``rundir.keep_training_run``, ``merge_training_data``), from
which its FL clients train. The global model reaches its agents over the bus (``get
fl/model``, the aggregator's queryable), never as a file.

It ends when the orchestrator it has seen leaves the bus (its liveliness token goes:
the run is over, or the orchestrator died), on SIGTERM or Ctrl-C, or after
``WAIT_FOR_RUN_S`` without seeing one; every child is stopped first (SIGTERM, then
SIGKILL), by its own PID.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from fedgrid.testbed.contracts.access import AccessError, Credential, credential_file, load_credential
from fedgrid.testbed.contracts.names import ORCHESTRATOR, Phase, host_user
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.rundir import (
    SCENARIO_FILE,
    keep_training_run,
    logs_dir,
    merge_training_data,
    write_scenario_text,
)
from fedgrid.testbed.contracts.scenario import load_scenario
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.runs.supervisor import ForkLauncher, Group, PopenLauncher
from fedgrid.testbed.shells.bus import Tls, add_tls_arguments, tls_from
from fedgrid.testbed.shells.freezer import frozen
from fedgrid.testbed.shells.node import ZenohShell
from fedgrid.testbed.shells.procutil import Stop, proc_state, raise_on_signals, signal_process

STATUS_PERIOD_S = 0.2  # s between two reports of the launcher's processes
WAIT_FOR_RUN_S = 900.0  # s a launcher waits for the run's orchestrator before it gives up
SIGNALS = frozenset({signal.SIGTERM, signal.SIGKILL, signal.SIGSTOP, signal.SIGCONT})  # what it passes on


class HostRole(Role):
    """The launcher ``host/<name>`` serving ``roles``. ``children`` starts its processes
    (a ``supervisor.Group``); ``connect``, ``tls`` and ``credentials`` (role -> credential,
    None on an insecure bus) are what each child is started with."""

    def __init__(self, user: str, roles: tuple[str, ...], out: Path, run_id: str, connect: str,
                 credentials: dict[str, Credential] | None, tls: Tls | None = None, children: Group | None = None):
        super().__init__()
        self.name, self.roles, self.out = user, tuple(roles), Path(out)
        self.run_id, self.connect, self.tls, self.credentials = run_id, connect, tls, credentials
        self.subscriptions = (f"launch/{user}",)
        self.children = children or Group(logs_dir(self.out, Phase.EXECUTE), PopenLauncher())
        self.serials: dict[str, int] = {}  # role -> the launch that started its process
        self.served = 0  # the last launch carried out
        self.orchestrator_seen = False
        self.started_at: float | None = None
        self.next_status = 0.0
        self.collected: int | None = None  # the training run (0-based) the last collect launch was for
        self.merged = False
        self._runs_of: tuple[str | None, int] = (None, 0)  # (scenario text, its training runs): parsed once

    # --- what the orchestrator asks --------------------------------------------------------

    def start(self, now: float) -> list[Out]:
        self.started_at = now
        self.notes.append(f"{self.name} serving {', '.join(self.roles)} of run {self.run_id}; waiting for its "
                          "orchestrator")
        return [self._report()]

    def handle(self, topic: str, msg: Message, now: float) -> list[Out]:
        if msg.kind != "launch":
            return super().handle(topic, msg, now)
        body = msg.body
        role = body["role"]
        if role not in self.roles:
            self.rejected += 1
            self.notes.append(f"launch {body['serial']}: {role} is not a role of this host ({', '.join(self.roles)})")
            return []
        if body["serial"] <= self.served:
            return []  # a repeat of one carried out
        self.served = body["serial"]
        if body["op"] == "signal":
            sig, proc = body["signal"], self.children.procs.get(role)
            if sig in SIGNALS and proc is not None:
                signal_process(proc, sig)
            return [self._report()]
        try:
            self._start_role(role, body)
        except (OSError, ValueError) as exc:  # a scenario it cannot write, a credential it lacks
            self.rejected += 1
            self.notes.append(f"launch {body['serial']}: cannot start {role}: {exc}")
        return [self._report()]

    def _start_role(self, role: str, body: dict) -> None:
        phase, run = body["phase"], body["training_run"]
        write_scenario_text(self.out, body["scenario"])
        self._keep_recordings(phase, run)
        argv = [sys.executable, *ForkLauncher.NODE, role, "--run-id", self.run_id, "--connect", self.connect,
                "--scenario", str(self.out / SCENARIO_FILE), "--out", str(self.out), "--phase", phase]
        if phase == Phase.COLLECT and run:
            argv += ["--training-run", str(run)]
        if body["clock"]:
            argv += ["--clock", body["clock"]]
        if self.tls is not None:
            argv += ["--tls-ca", self.tls.ca, "--tls-cert", self.tls.cert, "--tls-key", self.tls.key]
        secret = None
        if self.credentials is not None:
            if role not in self.credentials:
                raise ValueError(f"no credential for {role}")
            secret = ("--credential-fd", self.credentials[role].to_json())
        self.children.log_dir = logs_dir(self.out, phase)
        self.children.exited.pop(role, None)
        proc = self.children.start(role, argv, secret)
        self.serials[role] = self.served
        self.notes.append(f"launch {self.served}: {role} ({phase}{f', training run {run + 1}' if run else ''}) "
                          f"started as pid {proc.pid}")

    def _keep_recordings(self, phase: str, run: int) -> None:
        """With several training runs: what the last collect run left moves to
        ``training/run<k>/`` once another phase or run begins, and the runs are merged into
        each agent's one data set before the training (as the orchestrator does its own)."""
        runs = self._runs()
        if runs <= 1:
            return
        if self.collected is not None and (phase != Phase.COLLECT or run != self.collected):
            keep_training_run(self.out, self.collected)
            self.collected = None
        if phase == Phase.COLLECT:
            self.collected, self.merged = run, False
        elif phase == Phase.TRAIN and not self.merged:
            merge_training_data(self.out, runs)
            self.merged = True

    def _runs(self) -> int:
        """The scenario's training runs (0 without a training section)."""
        text = (self.out / SCENARIO_FILE).read_text()
        if self._runs_of[0] != text:
            training = load_scenario(self.out / SCENARIO_FILE).training
            self._runs_of = (text, len(training.runs) if training is not None else 0)
        return self._runs_of[1]

    # --- the orchestrator's presence, the report -------------------------------------------

    def on_peer(self, peer: str, alive: bool, now: float) -> list[Out]:
        if peer != ORCHESTRATOR:
            return []
        if alive:
            self.orchestrator_seen = True
            self.notes.append("the run's orchestrator is here")
            return [self._report()]
        if self.orchestrator_seen:
            self.notes.append("the run's orchestrator left: stopping this host's roles")
            self.finish()
        return []

    def finish(self) -> None:
        """Stop every child (SIGTERM, SIGKILL after a grace) and end."""
        self.notes += [line for _, line in self.children.stop_all()]
        self.done = True

    def on_timer(self, now: float) -> list[Out]:
        if (not self.orchestrator_seen and self.started_at is not None
                and now - self.started_at > WAIT_FOR_RUN_S):
            self.notes.append(f"no orchestrator of run {self.run_id} within {WAIT_FOR_RUN_S:.0f} s: leaving")
            self.finish()
            return []
        if self.children.poll() or now >= self.next_status:  # a child exited, or the report is due
            self.next_status = now + STATUS_PERIOD_S
            return [self._report()]
        return []

    def next_deadline(self) -> float | None:
        return None if self.done else self.next_status

    def _report(self) -> Out:
        children = {}
        for role, proc in self.children.procs.items():
            rc = proc.poll()
            state = "" if rc is not None else (proc_state(proc.pid) or "")
            children[role] = {"serial": self.serials.get(role, 0), "pid": proc.pid, "rc": rc, "state": state[:1],
                              "frozen": bool(rc is None and frozen(proc.pid))}
        body = {"serves": list(self.roles), "served": self.served, "children": children}
        return Out(f"launched/{self.name}", "launched", body)

    def stats(self) -> dict:
        live = sum(1 for p in self.children.procs.values() if p.poll() is None)
        return {**super().stats(), "serves": len(self.roles), "running": live, "served": self.served}


def load_host_credentials(folder: Path, user: str, roles: tuple[str, ...]) -> tuple[Credential, dict[str, Credential]]:
    """The launcher's credential and its roles' from ``folder`` (a ``router-config``
    ``credentials/``: ``host_<name>.json``, ``agent_G2.json``...). Raises AccessError."""

    def one(who: str) -> Credential:
        return load_credential(Path(folder) / credential_file(who))

    own = one(user)
    theirs = {r: one(r) for r in roles}
    wrong = [r for r, c in theirs.items() if c.run_id != own.run_id or c.user != r]
    if wrong or own.user != user:
        raise AccessError(f"{folder}: the credentials of {', '.join(wrong or [user])} are not of run {own.run_id}")
    return own, theirs


def add_host_arguments(p) -> None:
    """``testbed host``'s arguments on the ``argparse`` parser ``p``."""
    p.add_argument("name", help="this host's name in the run (testbed router-config ... --hosts NAME)")
    p.add_argument("--roles", required=True, help="comma-separated roles this host runs (agent/G2,agent/G3,center)")
    p.add_argument("--connect", required=True, help="the Zenoh router this host's roles use, e.g. tcp/10.0.0.6:7447")
    p.add_argument("--out", required=True, help="this host's run directory (logs, recordings, the scenario)")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--credentials", help="the run's credentials/ folder (testbed router-config ... --hosts NAME)")
    who.add_argument("--insecure-run-id", metavar="RUN_ID", help="an insecure bus (testbed up --insecure): its run id")
    add_tls_arguments(p)


def run_host(args) -> int:
    """Serve the run until it ends (see the module docstring): 0, 2 for what cannot be used
    (a credential, the router), 128 + the signal that stopped it."""
    raise_on_signals()
    user = host_user(args.name)
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {user} %(levelname)s %(message)s", stream=sys.stdout)
    log = logging.getLogger("fedgrid")
    roles = tuple(r for r in args.roles.split(",") if r)
    try:
        tls = tls_from(args)
        if args.credentials:
            own, theirs = load_host_credentials(Path(args.credentials), user, roles)
            run_id = own.run_id
        else:
            own, theirs, run_id = None, None, args.insecure_run_id
    except (AccessError, ValueError) as exc:
        print(f"testbed host: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    role = HostRole(user, roles, out, run_id, args.connect, theirs, tls)
    shell = ZenohShell(role, run_id, args.connect, log, None, own, tls)
    try:
        shell.run()
    except Stop as stop:
        log.info("stopped by %s", stop)
        return stop.exit_code
    except Exception as exc:  # zenoh's own error: no router there, or it refused the credential
        if shell.session is not None:
            raise
        print(f"testbed host: cannot connect to the router at {args.connect} as {user}: {str(exc).split(' at ')[0]}",
              file=sys.stderr)
        return 2
    finally:
        if not role.done:
            role.finish()
        for line in role.notes:
            log.info("%s", line)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="testbed host", description="start, signal and report a run's roles on this "
                                                                 "host, as the run's orchestrator asks over the bus")
    add_host_arguments(p)
    return run_host(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
