"""``testbed up``: the router and one OS process per role, run to the horizon, then stopped.

Every child is started in its own session (Ctrl-C reaches only the orchestrator, which stops
them in order), with FEDGRID_PARENT_PID set so that it dies with the orchestrator, and is
stopped by its own PID: SIGTERM, then SIGKILL after a grace period. Outcomes:

- the plant finishes: the run directory is completed, exit 0 (``processes.json`` has the
  router endpoint and every PID, ``telemetry.json`` the last telemetry of every process);
- Ctrl-C / SIGTERM: everything stops, exit 130;
- the plant or the router exits early, a child exits with an error of its own (a crash), or
  the start fails: everything stops, exit 1 with a one-line reason;
- an agent, the center or the aggregator killed by a signal: a modelled outage. The plant
  carries on without it (it notices through liveliness) and the exit is recorded as an event.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from testbed.bus import free_port, key, open_client, port_accepts
from testbed.roles import ROLE_NAMES
from testbed.rundir import default_run_dir, finish_run_dir, read_events, write_scenario
from testbed.scenario import Scenario

STOP_GRACE_S = 3.0
ROUTER_START_S = 10.0
DRAIN_S = 5.0  # after the plant's end, how long the others get to leave


def log_name(role: str) -> str:
    return role.replace("/", "_") + ".log"


@dataclass
class Group:
    """The child processes of one run, by role name."""

    log_dir: Path
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    exited: dict[str, int] = field(default_factory=dict)

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.log_dir / log_name(name), "ab")
        env = {**os.environ, "FEDGRID_PARENT_PID": str(os.getpid()), "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, env=env)
        log.close()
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
        return [n for n, p in self.procs.items() if p.poll() is None]

    def wait_all(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while self.alive() and time.monotonic() < end:
            time.sleep(0.05)

    def stop_all(self, grace: float = STOP_GRACE_S) -> None:
        """SIGTERM every live child (router last), then SIGKILL what is left; reap all."""
        roles = [n for n in self.procs if n != "router"]
        for batch in (roles, [n for n in self.procs if n == "router"]):
            for name in batch:
                _signal(self.procs[name], signal.SIGTERM)
            self._reap(batch, grace)

    def _reap(self, names: list[str], grace: float) -> None:
        end = time.monotonic() + grace
        for name in names:
            proc = self.procs[name]
            try:
                proc.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal(proc, signal.SIGKILL)
                proc.wait()


def _signal(proc: subprocess.Popen, sig: int) -> None:
    if proc.poll() is None:
        try:
            proc.send_signal(sig)
        except ProcessLookupError:
            pass


class _Interrupted(Exception):
    pass


def _raise_interrupt(signum, frame):
    raise _Interrupted(signal.Signals(signum).name)


@dataclass
class Progress:
    """Progress lines from the plant's telemetry (plain text; the live monitor comes later)."""

    scenario: Scenario
    stream: object = sys.stdout
    period_s: float = 2.0
    last: dict | None = None
    first_stepping: dict | None = None
    _printed: float = 0.0

    def on_telemetry(self, stats: dict) -> None:
        if stats.get("state") == "stepping" and self.first_stepping is None:
            self.first_stepping = stats
        self.last = stats

    def line(self) -> str | None:
        s = self.last
        if not s or s.get("state") not in ("stepping", "done"):
            return None
        text = f"t = {s['t']:.2f} / {s['horizon']:g} s"
        f = self.first_stepping
        if f and s["wall_time"] > f["wall_time"]:
            steps_per_s = (s["step"] - f["step"]) / (s["wall_time"] - f["wall_time"])
            text += f"  {steps_per_s:.0f} steps/s  {steps_per_s * self.scenario.plant.dt:.2f}x real time"
        if s.get("missing_actions"):
            text += f"  missing actions: {s['missing_actions']}"
        return text

    def tick(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._printed >= self.period_s:
            text = self.line()
            if text:
                print(text, file=self.stream, flush=True)
                self._printed = now


@dataclass
class UpResult:
    code: int
    out: Path
    reason: str | None = None
    metrics: dict | None = None
    startup_s: float | None = None
    steps_per_s: float | None = None


def up(scenario: Scenario, out: Path | None = None, connect: str | None = None, clock: str | None = None,
       remote: tuple[str, ...] = (), progress_stream=sys.stdout) -> UpResult:
    """Run ``scenario`` as separate processes over Zenoh. See the module docstring."""
    t_command = time.time()
    run_id = f"{time.strftime('%Y%m%d-%H%M%S')}_{scenario.name}_{secrets.token_hex(3)}"
    out = out or default_run_dir(scenario.name)
    write_scenario(out, scenario.to_dict())
    group = Group(out / "logs")
    events: list[dict] = []
    telemetry: dict[str, dict] = {}  # the last telemetry of every process
    progress = Progress(scenario, progress_stream)
    session = None
    reason: str | None = None
    code = 1
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        if connect:
            endpoint = connect
        else:
            endpoint = _start_router(group)
        try:
            session = open_client(endpoint)
        except Exception as exc:  # zenoh raises its own ZError
            raise RouterError(f"cannot connect to the Zenoh router at {endpoint}: {exc}") from None
        session.declare_subscriber(key(run_id, "telemetry/**"), lambda s: _on_telemetry(s, progress, telemetry))
        argv_tail = ["--run-id", run_id, "--connect", endpoint, "--scenario", str(out / "scenario.yaml"), "--out", str(out)]
        if clock:
            argv_tail += ["--clock", clock]
        for name in ROLE_NAMES:
            if name not in remote:
                group.start(name, [sys.executable, "-m", "testbed.node", name, *argv_tail])
        _write_processes(out, run_id, endpoint, group)
        if remote:
            print(f"waiting for remote roles {', '.join(remote)}: run on their hosts\n  testbed node ROLE "
                  + " ".join(argv_tail[:4]) + f" --scenario <copy of {out / 'scenario.yaml'}>", file=progress_stream)
        code, reason = _supervise(group, events, progress, out)
    except _Interrupted as exc:
        code, reason = 130, f"interrupted ({exc})"
    except KeyboardInterrupt:
        code, reason = 130, "interrupted (SIGINT)"
    except RouterError as exc:
        code, reason = 1, str(exc)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        try:
            if code == 0:
                group.wait_all(DRAIN_S)
            group.stop_all()
        finally:
            if session is not None:
                session.close()
    (out / "telemetry.json").write_text(json.dumps(telemetry, indent=1, sort_keys=True) + "\n")
    result = UpResult(code, out, reason)
    if progress.first_stepping:
        result.startup_s = _startup_s(out, t_command)
    if code == 0:
        from plant.network import load_ieee39

        plant_events = read_events(out / "plant_events.jsonl")
        (out / "plant_events.jsonl").unlink()
        result.metrics = finish_run_dir(out, scenario, load_ieee39(), plant_events + events)
        last, first = progress.last, progress.first_stepping
        if last and first and last["wall_time"] > first["wall_time"]:
            result.steps_per_s = (last["step"] - first["step"]) / (last["wall_time"] - first["wall_time"])
    return result


def _startup_s(out: Path, t_command: float) -> float | None:
    try:
        started = json.loads((out / "plant_result.json").read_text()).get("started_wall")
    except (OSError, ValueError):
        return None
    return None if started is None else started - t_command


class RouterError(RuntimeError):
    pass


def _start_router(group: Group) -> str:
    for _ in range(3):
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        proc = group.start("router", [sys.executable, "-m", "testbed.router", "--listen", endpoint])
        end = time.monotonic() + ROUTER_START_S
        while time.monotonic() < end and proc.poll() is None:
            if port_accepts(port):
                return endpoint
            time.sleep(0.05)
        if proc.poll() is None:
            break
        del group.procs["router"]  # the port was taken meanwhile: try another
    raise RouterError("the Zenoh router did not start (see logs/router.log)")


def _on_telemetry(sample, progress: Progress, telemetry: dict) -> None:
    from testbed import wire

    try:
        msg = wire.decode(sample.payload.to_bytes(), frozenset({"telemetry"}))
    except wire.DecodeError:
        return
    telemetry[msg.body["role"]] = msg.body["stats"]
    if msg.body["role"] == "plant":
        progress.on_telemetry(msg.body["stats"])


def _write_processes(out: Path, run_id: str, endpoint: str, group: Group) -> None:
    """``processes.json``: the run id, the router endpoint and the PID of every process."""
    info = {"run_id": run_id, "endpoint": endpoint, "orchestrator": os.getpid(),
            "pids": {name: p.pid for name, p in group.procs.items()}}
    (out / "processes.json").write_text(json.dumps(info, indent=1) + "\n")


def _supervise(group: Group, events: list[dict], progress: Progress, out: Path) -> tuple[int, str | None]:
    while True:
        for name, rc in group.poll():
            t_sim = (progress.last or {}).get("t")
            if name == "plant":
                progress.tick(force=True)
                if rc == 0:
                    return 0, None
                return 1, f"the plant exited with code {rc}: {_plant_reason(out) or 'see logs/plant.log'}"
            if name == "router":
                return 1, f"the Zenoh router exited with code {rc} (see logs/router.log)"
            if rc > 0:
                return 1, f"{name} crashed with exit code {rc} (see logs/{log_name(name)})"
            if rc == 0:
                continue  # a role leaves with 0 only when told to (end of run)
            what = f"{name} exited (signal {signal.Signals(-rc).name})"
            events.append({"t": t_sim, "step": None, "kind": "process_exit", "what": what, "process": name,
                           "returncode": rc, "wall_time": time.time()})
            print(what + "; the run goes on without it", file=progress.stream, flush=True)
        progress.tick()
        time.sleep(0.05)


def _plant_reason(out: Path) -> str | None:
    try:
        return json.loads((out / "plant_result.json").read_text()).get("reason")
    except (OSError, ValueError):
        return None
