"""``testbed up``: the router and one OS process per role, run to the horizon, then stopped.

A scenario with a training section runs in phases (``testbed.roles``): ``collect`` (the
training run; ends when the plant finishes), ``train`` (the federated rounds; ends when the
aggregator has written the final model) and ``execute``; each phase's processes are stopped
before the next starts, the router stays. A cached model (``model_cache``) skips the first
two. Every child is started in its own session (Ctrl-C reaches only the orchestrator, which stops
them in order), with FEDGRID_PARENT_PID set so that it dies with the orchestrator, and is
stopped by its own PID: SIGTERM, then SIGKILL after a grace period. Outcomes:

- the plant finishes: the run directory is completed, exit 0 (``processes.json`` has the
  router endpoint and every PID, ``telemetry.json`` the last telemetry of every process,
  ``<phase>/<role>`` for the collect and train phases);
- Ctrl-C / SIGTERM: everything stops, exit 130;
- the plant or the router exits early, a child exits with an error of its own (a crash), or
  the start fails: everything stops, exit 1 with a one-line reason;
- an agent, the center or the aggregator killed by a signal: a modelled outage. The plant
  carries on without it (it notices through liveliness) and the exit is recorded as an event.
  In the train phase a killed aggregator is restarted with ``--resume`` (up to
  ``MAX_AGGREGATOR_RESTARTS`` times) and continues after its last checkpointed round.

The scenario's ``outages`` are carried out here, with real signals (``testbed.outages``):
SIGKILL and a restart (an aggregator with ``--resume``), or SIGSTOP and SIGCONT. Execution
outages are timed by the simulated time of the plant's ``pdc`` frames (the orchestrator
listens to them; an action lands within a poll, ~50 ms of wall time, after its time),
training outages by the rounds in ``fl_rounds.jsonl``. Each action is an event
(``process_killed``, ``process_restarted``, ``process_paused``, ``process_resumed``).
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
from testbed.outages import OutagePlan
from testbed.rundir import default_run_dir, finish_run_dir, read_events, write_scenario
from testbed.progress import Progress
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
        """SIGTERM every live child (router last), then SIGKILL what is left; reap all. A
        paused child (SIGSTOP) is continued first, so that it can leave."""
        roles = [n for n in self.procs if n != "router"]
        for name in roles:
            _signal(self.procs[name], signal.SIGCONT)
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
class UpResult:
    code: int
    out: Path
    reason: str | None = None
    metrics: dict | None = None
    startup_s: float | None = None
    steps_per_s: float | None = None
    model_source: str | None = None  # "trained", "cache" or None
    wall_s: dict = field(default_factory=dict)  # per phase

    def checked(self) -> "UpResult":
        """This result if the run finished; Ctrl-C (130) raises KeyboardInterrupt, so that a
        caller running several (a benchmark) stops too; any other failure RuntimeError."""
        if self.code == 130:
            raise KeyboardInterrupt
        if self.code != 0:
            raise RuntimeError(f"testbed up failed: {self.reason}")
        return self


class PhaseFailed(Exception):
    def __init__(self, code: int, reason: str):
        self.code, self.reason = code, reason
        super().__init__(reason)


@dataclass
class Run:
    """What every phase of one ``testbed up`` shares."""

    scenario: Scenario
    out: Path
    run_id: str
    endpoint: str
    clock: str | None
    remote: tuple[str, ...]
    progress: Progress
    router: Group
    events: list[dict] = field(default_factory=list)
    group: Group | None = None  # the running phase's processes
    plan: OutagePlan | None = None
    sim_step: int | None = None  # the step of the last pdc frame seen (execution with outages)
    publisher: object = None  # Zenoh publisher of ``events``: observers (the monitor) see them live
    status: object = None  # Zenoh publisher of ``telemetry/orchestrator``: the phase, for observers that attach late
    _status_at: float = 0.0

    def publish_status(self, phase: str) -> None:
        """Twice a second: the phase and the processes' PIDs on ``telemetry/orchestrator``."""
        now = time.monotonic()
        if self.status is None or now - self._status_at < 0.5:
            return
        self._status_at = now
        from testbed import wire

        try:
            self.status.put(wire.encode("telemetry", "orchestrator", 0, None, None,
                                        {"role": "orchestrator", "stats": {"phase": phase, "pid": os.getpid()}}))
        except Exception:  # an observer's channel must never stop the run
            pass

    def event(self, ev: dict, record: bool = True) -> None:
        """Record an event of the run (``events.jsonl``) and publish it on ``events``."""
        if record:
            self.events.append(ev)
        if self.progress.monitor is not None:
            self.progress.monitor.on_event(ev["kind"], ev["what"], ev.get("t"))
        if self.publisher is not None:
            from testbed import wire

            try:
                self.publisher.put(wire.encode("event", "orchestrator", len(self.events), ev.get("step"), ev.get("t"),
                                               {"kind": ev["kind"], "what": ev["what"][:400]}))
            except Exception:  # an observer's channel must never stop the run
                pass

    def phase(self, phase: str) -> None:
        self.event({"t": None, "step": None, "kind": "phase", "what": phase}, record=False)  # for observers only

    def argv(self, name: str, phase: str, resume: bool = False) -> list[str]:
        tail = ["--run-id", self.run_id, "--connect", self.endpoint, "--scenario", str(self.out / "scenario.yaml"),
                "--out", str(self.out), "--phase", phase]
        if self.clock:
            tail += ["--clock", self.clock]
        if resume:
            tail.append("--resume")
        return [sys.executable, "-m", "testbed.node", name, *tail]


def up(scenario: Scenario, out: Path | None = None, connect: str | None = None, clock: str | None = None,
       remote: tuple[str, ...] = (), progress_stream=sys.stdout, retrain: bool = False,
       cache: Path | None = None) -> UpResult:
    """Run ``scenario`` as separate processes over Zenoh. See the module docstring."""
    from testbed import model_cache
    from testbed.roles import phases

    t_command = time.time()
    run_id = f"{time.strftime('%Y%m%d-%H%M%S')}_{scenario.name}_{secrets.token_hex(3)}"
    out = out or default_run_dir(scenario.name)
    write_scenario(out, scenario.to_dict())
    router = Group(out / "logs")
    telemetry: dict[str, dict] = {}  # the last telemetry of every process
    progress = Progress(scenario, progress_stream)
    session = None
    run: Run | None = None
    result = UpResult(1, out)
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    # Ctrl-C stops the run even when it was started with SIGINT ignored (e.g. `testbed up ... &`
    # from a script, which a later `kill -INT` should still stop)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        endpoint = connect or _start_router(router)
        try:
            session = open_client(endpoint)
        except Exception as exc:  # zenoh raises its own ZError
            raise RouterError(f"cannot connect to the Zenoh router at {endpoint}: {exc}") from None
        session.declare_subscriber(key(run_id, "telemetry/**"), lambda s: _on_telemetry(s, progress, telemetry))
        run = Run(scenario, out, run_id, endpoint, clock, remote, progress, router, plan=OutagePlan(list(scenario.outages)))
        if any(o.phase == "execute" for o in scenario.outages):
            session.declare_subscriber(key(run_id, "pdc"), lambda s: _on_pdc(s, run))
        import zenoh

        remote_drop = {"congestion_control": zenoh.CongestionControl.DROP, "allowed_destination": zenoh.Locality.REMOTE}
        run.publisher = session.declare_publisher(key(run_id, "events"), **remote_drop)
        run.status = session.declare_publisher(key(run_id, "telemetry/orchestrator"), **remote_drop)
        if progress.monitor is not None:  # the live view under the bars: the plant's events and the liveliness
            session.declare_subscriber(key(run_id, "events"), lambda s: _on_event(s, progress.monitor))
            session.liveliness().declare_subscriber(key(run_id, "alive/**"), lambda s: _on_alive(s, run_id, progress.monitor),
                                                    history=True)
            progress.monitor.run_id = run_id
        labelled = len(phases(scenario)) > 1
        if scenario.training is not None:
            cache = cache or model_cache.cache_root(out)
            cached = None if retrain else model_cache.lookup(cache, scenario)
            if cached is not None:
                model_cache.restore(cached, out)
                result.model_source = "cache"
                run.event({"t": 0.0, "step": 0, "kind": "model", "what": f"global model from the cache ({cached.name})"})
                progress.say(f"global model from the cache ({cached.name}): collection and training skipped")
            else:
                for stale in ("checkpoint.npz", "fl_rounds.jsonl", "model.npz"):  # an old run in --out
                    (out / stale).unlink(missing_ok=True)
                for phase in ("collect", "train"):
                    t0 = time.perf_counter()
                    progress.start_phase(phase, labelled)
                    run.phase(phase)
                    _run_phase(run, phase)
                    result.wall_s[phase] = time.perf_counter() - t0
                _finish_collect(out, scenario)
                model_cache.store(cache, out, scenario)
                result.model_source = "trained"
                run.event({"t": 0.0, "step": 0, "kind": "model", "what": "global model trained in this run"})
        t0 = time.perf_counter()
        t_execute = time.time()
        progress.start_phase("execute", labelled)
        run.phase("execute")
        _run_phase(run, "execute")
        result.wall_s["execute"] = time.perf_counter() - t0
        result.code = 0
        result.startup_s = _startup_s(out, t_execute if scenario.training is not None else t_command)
        result.steps_per_s = progress.steps_per_s()
    except PhaseFailed as exc:
        result.code, result.reason = exc.code, exc.reason
    except _Interrupted as exc:
        result.code, result.reason = 130, f"interrupted ({exc})"
    except KeyboardInterrupt:
        result.code, result.reason = 130, "interrupted (SIGINT)"
    except RouterError as exc:
        result.code, result.reason = 1, str(exc)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        progress.close()
        try:
            if run is not None and run.group is not None:
                run.group.stop_all()
            router.stop_all()
        finally:
            if session is not None:
                session.close()
    (out / "telemetry.json").write_text(json.dumps(telemetry, indent=1, sort_keys=True) + "\n")
    if result.code == 0:
        from plant.network import load_ieee39

        plant_events = read_events(out / "plant_events.jsonl")
        (out / "plant_events.jsonl").unlink()
        result.metrics = finish_run_dir(out, scenario, load_ieee39(), plant_events + run.events, telemetry)
    return result


def _finish_collect(out: Path, scenario: Scenario) -> None:
    """The training run's resolved scenario and events next to its trajectory."""
    from testbed.rundir import write_events

    tdir = out / "training"
    write_scenario(tdir, scenario.training_scenario().to_dict())
    write_events(tdir / "events.jsonl", read_events(tdir / "plant_events.jsonl"))
    (tdir / "plant_events.jsonl").unlink()


MAX_AGGREGATOR_RESTARTS = 3


def _run_phase(run: Run, phase: str) -> None:
    """Start the phase's processes, supervise them until its main role is done, stop them.
    Raises PhaseFailed (or an interrupt) otherwise."""
    from testbed.roles import phase_roles

    names = phase_roles(phase, run.scenario)
    main = names[0]
    run.group = group = Group(run.out / "logs" if phase == "execute" else run.out / "logs" / phase)
    remote = run.remote if phase == "execute" else ()
    for name in names:
        if name not in remote:
            group.start(name, run.argv(name, phase))
    _write_processes(run, phase)
    if remote:
        run.progress.say(f"waiting for remote roles {', '.join(remote)}: run on their hosts\n  testbed node ROLE "
                         + " ".join(run.argv("ROLE", phase)[4:8]) + f" --scenario <copy of {run.out / 'scenario.yaml'}>")
    _supervise(run, group, phase, main)
    group.wait_all(DRAIN_S)
    group.stop_all()
    run.group = None


def _on_pdc(sample, run: Run) -> None:
    import msgpack

    try:
        step = msgpack.unpackb(sample.payload.to_bytes(), raw=False).get("step")
    except Exception:  # not ours to judge: the center rejects and counts bad frames
        return
    if isinstance(step, int):
        run.sim_step = step


def _sim_time(run: Run) -> float | None:
    return None if run.sim_step is None else run.sim_step * run.scenario.plant.dt


def _rounds_done(run: Run) -> int:
    try:
        return (run.out / "fl_rounds.jsonl").read_bytes().count(b"\n")
    except OSError:
        return 0


def _apply_outages(run: Run, group: Group, phase: str) -> None:
    """Carry out the scripted outages that are due (see the module docstring)."""
    plan = run.plan
    if plan is None or not any(o.phase == phase for o in plan.outages):
        return
    t = _sim_time(run) if phase == "execute" else None
    for action in plan.due(phase, t, _rounds_done(run) if phase == "train" else None, time.monotonic()):
        name, proc = action.process, group.procs.get(action.process)
        if proc is None:
            continue  # a remote role: not ours to signal
        if action.do == "kill":
            _signal(proc, signal.SIGKILL)
            kind, what = "process_killed", f"{name} killed (SIGKILL): {action.outage.describe()}"
        elif action.do == "stop":
            _signal(proc, signal.SIGSTOP)
            kind, what = "process_paused", f"{name} paused (SIGSTOP): {action.outage.describe()}"
        elif action.do == "cont":
            _signal(proc, signal.SIGCONT)
            kind, what = "process_resumed", f"{name} resumed (SIGCONT)"
        else:
            proc.wait()
            group.exited.pop(name, None)
            group.start(name, run.argv(name, phase, resume=name == "aggregator" and phase == "train"))
            _write_processes(run, phase)
            kind, what = "process_restarted", f"{name} restarted"
            if phase == "train":  # the aggregator resumes from its checkpoint; a client rejoins the open round
                what += (" with --resume" if name == "aggregator" else "") + f": resumes at round {_rounds_done(run) + 1}"
        t_now = _sim_time(run) if phase == "execute" else None
        run.event({"t": t_now, "step": run.sim_step if phase == "execute" else None, "kind": kind, "what": what,
                           "process": name, "phase": phase, "wall_time": time.time(),
                           **({"round": _rounds_done(run)} if phase == "train" else {})})
        run.progress.say(what)


def _supervise(run: Run, group: Group, phase: str, main: str) -> None:
    """Watch the phase's processes until ``main`` exits 0 (then return); apply the rules of
    the module docstring to every other exit. Raises PhaseFailed."""
    restarts = 0
    while True:
        _apply_outages(run, group, phase)
        run.publish_status(phase)
        for name, rc in group.poll():
            t_sim = (run.progress.last or {}).get("t")
            if run.plan is not None and run.plan.is_down(name) and rc < 0:
                continue  # the scripted outage itself (recorded as process_killed)
            if name == main:
                run.progress.tick(force=True)
                if rc == 0:
                    return
                if name == "aggregator" and rc < 0 and restarts < MAX_AGGREGATOR_RESTARTS:
                    restarts += 1
                    what = f"aggregator exited (signal {signal.Signals(-rc).name}); restarted with --resume"
                    run.event({"t": None, "step": None, "kind": "process_restart", "what": what,
                                       "process": name, "returncode": rc, "wall_time": time.time()})
                    run.progress.say(what)
                    group.exited.pop(name)
                    group.start(name, run.argv(name, phase, resume=True))
                    _write_processes(run, phase)
                    continue
                if name == "plant":
                    where = run.out / "training" if phase == "collect" else run.out
                    raise PhaseFailed(1, f"the plant exited with code {rc}: {_plant_reason(where) or 'see logs/plant.log'}")
                raise PhaseFailed(1, f"{name} exited with code {rc} in the {phase} phase (see its log)")
            if rc > 0:
                raise PhaseFailed(1, f"{name} crashed with exit code {rc} (see {group.log_dir / log_name(name)})")
            if rc == 0:
                continue  # a role leaves with 0 only when told to (end of run)
            what = f"{name} exited (signal {signal.Signals(-rc).name})"
            run.event({"t": t_sim, "step": None, "kind": "process_exit", "what": what, "process": name,
                               "returncode": rc, "wall_time": time.time()})
            run.progress.say(what + "; the run goes on without it")
        router = run.router.procs.get("router")
        if router is not None and router.poll() is not None:
            raise PhaseFailed(1, f"the Zenoh router exited with code {router.returncode} (see logs/router.log)")
        run.progress.tick()
        time.sleep(0.05)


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
    role = msg.body["role"]
    telemetry[role if progress.phase == "execute" else f"{progress.phase}/{role}"] = msg.body["stats"]
    progress.on_telemetry(msg.body["role"], msg.body["stats"])


def _on_event(sample, monitor) -> None:
    from testbed import wire

    try:
        msg = wire.decode(sample.payload.to_bytes(), frozenset({"event"}))
    except wire.DecodeError:
        return
    monitor.on_event(msg.body["kind"], msg.body["what"], msg.t)


def _on_alive(sample, run_id: str, monitor) -> None:
    import zenoh

    name = str(sample.key_expr)[len(key(run_id, "alive/")):]
    monitor.on_alive(name, sample.kind == zenoh.SampleKind.PUT)


def _write_processes(run: Run, phase: str) -> None:
    """``processes.json``: the run id, the router endpoint, the phase and the PID of every
    process (rewritten when a phase starts or a process is restarted)."""
    pids = {name: p.pid for name, p in run.router.procs.items()}
    if run.group is not None:
        pids.update({name: p.pid for name, p in run.group.procs.items()})
    info = {"run_id": run.run_id, "endpoint": run.endpoint, "orchestrator": os.getpid(), "phase": phase, "pids": pids}
    tmp = run.out / "processes.json.tmp"
    tmp.write_text(json.dumps(info, indent=1) + "\n")
    os.replace(tmp, run.out / "processes.json")


def _plant_reason(out: Path) -> str | None:
    """Why the plant failed, from the ``plant_result.json`` it wrote in ``out``."""
    try:
        return json.loads((out / "plant_result.json").read_text()).get("reason")
    except (OSError, ValueError):
        return None
