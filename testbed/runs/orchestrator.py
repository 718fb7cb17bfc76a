"""``testbed up``: the router and one OS process per role, run to the horizon, then stopped.

A scenario with a training section runs in phases (``testbed.shells.phase_roles``): ``collect`` (the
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
- a process dies, hangs or crashes: what follows is ``testbed.runs.supervision``'s policy,
  applied by the phase's ``testbed.runs.supervisor.Supervisor`` (the
  router or the plant: exit 1 with a one-line reason naming it; an agent, the center or the
  aggregator: restarted, the run carrying the outage meanwhile; in the collect phase the
  phase starts again); a crash of its own (a non-zero exit) or a failed start: exit 1.

The scenario's ``outages`` are carried out by the ``Supervisor``, with real signals (``testbed.contracts.outages``):
SIGKILL and a restart (an aggregator with ``--resume``), or SIGSTOP and SIGCONT. Execution
outages are timed by the simulated time of the plant's ``pdc`` frames (the orchestrator
listens to them; an action lands within a poll, ~50 ms of wall time, after its time),
training outages by the rounds in ``fl_rounds.jsonl``. Each action is an event
(``process_killed``, ``process_restarted``, ``process_paused``, ``process_resumed``).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from secrets import token_hex

from fedgrid.testbed.contracts import rundir, wire
from fedgrid.testbed.contracts.access import Secrets
from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.names import ORCHESTRATOR, PLANT, ROUTER, Phase
from fedgrid.testbed.contracts.outages import OutagePlan
from fedgrid.testbed.contracts.protocol import EVENT_TOPICS, kinds_for_topic, sender_ok
from fedgrid.testbed.contracts.rundir import (
    LOGS_DIR,
    SCENARIO_FILE,
    default_run_dir,
    finish_collect,
    logs_dir,
    phase_dir,
    read_plant_result,
    remove_secrets,
    rounds_done,
    take_run_events,
    write_processes,
    write_scenario,
    write_secrets,
    write_telemetry,
)
from fedgrid.testbed.contracts.scenario import Scenario, grid_model
from fedgrid.testbed.runs.observer import RunObserver
from fedgrid.testbed.runs.phases import drive
from fedgrid.testbed.runs.remote import RemoteError, RemoteLauncher
from fedgrid.testbed.runs.run_metrics import finish_run_dir
from fedgrid.testbed.runs.supervision import MAX_PHASE_RESTARTS, Watchdog
from fedgrid.testbed.runs.supervisor import (
    STOP_GRACE_S,  # noqa: F401 (Group.stop_all's default, for its users)
    ForkLauncher,
    Group,
    Launcher,
    PhaseFailed,
    PopenLauncher,
    RestartPhase,
    RunHooks,
    Supervisor,
)
from fedgrid.testbed.shells.bus import Tls, free_port, key, open_client, port_accepts
from fedgrid.testbed.shells.forkserver import ForkServer, ForkServerError
from fedgrid.testbed.shells.inbox import RateGate
from fedgrid.testbed.shells.pacing import PacedPublisher, Pacer
from fedgrid.testbed.shells.phase_roles import phase_roles, phases
from fedgrid.testbed.shells.procutil import proc_state

ROUTER_START_S = 30.0  # s; a machine at load 12 on 2 cores once took more than 10 s to start the router
DRAIN_S = 5.0  # after the plant's end, how long the others get to leave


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

    def checked(self) -> UpResult:
        """This result if the run finished; Ctrl-C (130) raises KeyboardInterrupt, so that a
        caller running several (a benchmark) stops too; any other failure RuntimeError."""
        if self.code == 130:
            raise KeyboardInterrupt
        if self.code != 0:
            raise RuntimeError(f"testbed up failed: {self.reason}")
        return self


@dataclass
class Run:
    """What every phase of one ``testbed up`` shares."""

    scenario: Scenario
    out: Path
    run_id: str
    endpoint: str
    clock: str | None
    progress: RunObserver
    router: Group
    secrets: Secrets | None = None  # None: an insecure bus (--insecure)
    tls: Tls | None = None
    events: list[Event] = field(default_factory=list)  # the orchestrator's own and the phase driver's
    group: Group | None = None  # the running phase's processes
    plan: OutagePlan | None = None
    sim_step: int | None = None  # the step of the last pdc frame seen (execution with outages)
    publisher: object = None  # Zenoh publisher of ``events``: observers (the monitor) see them live
    status: object = None  # Zenoh publisher of ``telemetry/orchestrator``: the phase, for observers that attach late
    _status_at: float = 0.0
    session: object = None  # the orchestrator's Zenoh session: its router link is the router's liveness probe
    watchdog: Watchdog = field(default_factory=Watchdog)
    disturbed: list[str] = field(default_factory=list)  # unscripted deaths and hangs in collect or train
    current: str = Phase.EXECUTE  # the running phase
    plant_t: float | None = None  # the simulated time (s) of the plant's latest telemetry
    labelled: bool = False  # several phases: the progress lines name theirs
    forks: ForkServer | None = None  # the preloaded fork server the roles start from
    wall_s: dict = field(default_factory=dict)  # per phase
    execute_started: float | None = None  # wall clock (s since the epoch)
    unkillable: list[dict] = field(default_factory=list)  # processes that outlived SIGKILL: process, pid, state, phase
    launcher: Launcher = field(default_factory=PopenLauncher)  # how the phases' processes are started
    training_run: int = 0  # in collect: which training run of training.faults (0-based)

    def run_phase(self, phase: str, training_run: int = 0) -> None:
        """One phase as a process group (the phase driver's shell); in collect, training run
        ``training_run`` (0-based; the phase's wall time is the sum over the runs)."""
        t0 = time.perf_counter()
        self.current = phase
        self.training_run = training_run
        if phase == Phase.EXECUTE:
            self.execute_started = time.time()
        self.progress.start_phase(phase, self.labelled)
        self.phase(phase)
        _run_phase(self, phase)
        if phase == Phase.COLLECT:
            _finish_collect(self.out, self.scenario, training_run)
        earlier = self.wall_s.get(phase, 0.0) if training_run else 0.0
        self.wall_s[phase] = earlier + time.perf_counter() - t0

    def router_up(self) -> bool | None:
        """Whether the orchestrator's session has a router now (None without a session)."""
        if self.session is None:
            return None
        try:
            return any(True for _ in self.session.info.routers_zid())
        except Exception:  # a closed session
            return False

    def publish_status(self, phase: str) -> None:
        """Twice a second: the phase and the processes' PIDs on ``telemetry/orchestrator``."""
        now = time.monotonic()
        if self.status is None or now - self._status_at < 0.5:
            return
        self._status_at = now

        try:
            self.status.put(wire.encode("telemetry", ORCHESTRATOR, 0, None, None,
                                        {"role": ORCHESTRATOR, "stats": {"phase": phase, "pid": os.getpid()}}))
        except Exception:  # an observer's channel must never stop the run
            pass

    def event(self, ev: Event | dict, record: bool = True) -> None:
        """Record an event of the run (``events.jsonl``) and publish it on ``events``; a
        dict is read as an event's JSON record (``Event.from_json``)."""
        ev = ev if isinstance(ev, Event) else Event.from_json(ev)
        if record:
            self.events.append(ev)
        self.progress.on_event(ev.kind, ev.what, ev.t)
        if self.publisher is not None:
            try:
                self.publisher.put(wire.encode("event", ORCHESTRATOR, len(self.events), ev.step, ev.t,
                                               {"kind": ev.kind, "what": ev.what[:400]}))
            except Exception:  # an observer's channel must never stop the run
                pass

    def phase(self, phase: str) -> None:
        self.event(Event(None, None, "phase", phase), record=False)  # for observers only

    def argv(self, name: str, phase: str, resume: bool = False) -> list[str]:
        tail = ["--run-id", self.run_id, "--connect", self.endpoint, "--scenario", str(self.out / SCENARIO_FILE),
                "--out", str(self.out), "--phase", phase]
        if self.clock:
            tail += ["--clock", self.clock]
        if resume:
            tail.append("--resume")
        if phase == Phase.COLLECT and self.training_run:
            tail += ["--training-run", str(self.training_run)]
        if self.tls is not None:
            tail += ["--tls-ca", self.tls.ca, "--tls-cert", self.tls.cert, "--tls-key", self.tls.key]
        return [sys.executable, *ForkLauncher.NODE, name, *tail]

    def secret(self, name: str) -> tuple[str, str] | None:
        """How role ``name`` gets its credential on a secure bus: (flag, text), or None."""
        return None if self.secrets is None else ("--credential-fd", self.secrets.credential(name).to_json())

    def left_behind(self, group: Group, name: str, line: str, phase: str | None = None) -> None:
        """``name`` outlived its SIGKILL (``Group.kill``/``stop_all``): one line, an event, a
        record in ``outcome.json``; the command goes on without waiting for it."""
        pid, phase = group.procs[name].pid, phase or self.current
        self.unkillable.append({"process": name, "pid": pid, "state": proc_state(pid), "phase": phase, "what": line})
        self.event({"t": self.plant_t if phase == Phase.EXECUTE else None, "step": None, "kind": "process_unkillable",
                    "what": line, "process": name, "phase": phase, "pid": pid, "wall_time": time.time()})
        self.progress.say(line)

    def stop_group(self, group: Group) -> None:
        """``group.stop_all()``, every child left behind recorded."""
        for name, line in group.stop_all():
            self.left_behind(group, name, line)


def up(scenario: Scenario, out: Path | None = None, connect: str | None = None, clock: str | None = None,
       remote: tuple[str, ...] = (), progress: RunObserver | None = None, retrain: bool = False,
       cache: Path | None = None, insecure: bool = False, secrets: Secrets | None = None,
       tls: Tls | None = None, forkserver: bool = True) -> UpResult:
    """Run ``scenario`` as separate processes over Zenoh. See the module docstring.
    ``progress`` is told what happens (the CLI passes its progress bars and live view).
    The bus is secure unless ``insecure``: fresh credentials for the embedded router, or
    ``secrets`` (from ``testbed router-config``) for the external router at ``connect``.
    The local roles are forked from a preloaded fork server (``shells.forkserver``) unless
    ``forkserver`` is False (``testbed bench transport`` measures both)."""

    t_command = time.time()
    run_id = f"{time.strftime('%Y%m%d-%H%M%S')}_{scenario.name}_{token_hex(3)}"
    if insecure:
        secrets = None
    elif secrets is None:
        if connect:
            raise ValueError("a secure run on an external router needs that router's secrets "
                             "(testbed router-config SCENARIO --out DIR, then --secrets DIR/secrets.json)")
        secrets = Secrets.new(run_id, scenario.agents, scenario.reference)
    elif (secrets.agents, secrets.reference) != (scenario.agents, scenario.reference):
        raise ValueError(f"the secrets are for a run with agents {', '.join(secrets.agents)} and reference "
                         f"{secrets.reference}, not this scenario's")
    else:
        run_id = secrets.run_id  # the key space the external router's access control names
    out = out or default_run_dir(scenario.name)
    write_scenario(out, scenario.to_dict())
    if secrets is not None:  # for the monitor and `testbed router-config RUN_DIR`; removed when the run ends
        write_secrets(out, secrets.to_json())
    router = Group(out / LOGS_DIR)
    telemetry: dict[str, dict] = {}  # the last telemetry of every process
    progress = progress or RunObserver()
    session = None
    run: Run | None = None
    result = UpResult(1, out)
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    # Ctrl-C stops the run even when it was started with SIGINT ignored (e.g. `testbed up ... &`
    # from a script, which a later `kill -INT` should still stop)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    forks = None
    try:
        if forkserver:  # preloads while the router starts
            (out / LOGS_DIR).mkdir(parents=True, exist_ok=True)
            forks = ForkServer.launch(out / LOGS_DIR / "forkserver.log",
                                      {**os.environ, "FEDGRID_PARENT_PID": str(os.getpid()), "PYTHONUNBUFFERED": "1"})
        endpoint = connect or _start_router(router, secrets)
        if forks is not None:
            try:
                forks.wait_ready()
            except ForkServerError as exc:
                progress.say(f"{exc} (see logs/forkserver.log): the roles start from scratch")
                forks = None
        try:
            session = open_client(endpoint, secrets.credential(ORCHESTRATOR) if secrets else None, tls)
        except Exception as exc:  # zenoh raises its own ZError
            raise RouterError(f"cannot connect to the Zenoh router at {endpoint}"
                              f"{' as orchestrator' if secrets else ''}: {str(exc).split(' at ')[0]}") from None
        run = Run(scenario, out, run_id, endpoint, clock, progress, router, secrets, tls,
                  plan=OutagePlan(list(scenario.outages)), session=session, labelled=len(phases(scenario)) > 1,
                  forks=forks, launcher=ForkLauncher(forks) if forks is not None else PopenLauncher())
        if remote:  # the roles on other hosts, through their launchers (testbed host); they leave when it goes
            hint = ("--connect <its router> --out DIR" + (" --credentials <the credentials/ folder of testbed "
                    "router-config ... --hosts NAME>" if secrets is not None else f" --insecure-run-id {run_id}"))
            run.launcher = RemoteLauncher(session, run_id, remote, (out / SCENARIO_FILE).read_text(), run.launcher,
                                          progress.say, hint)
            token = session.liveliness().declare_token(key(run_id, f"alive/{ORCHESTRATOR}"))  # noqa: F841 (held)
        prefix, gate = key(run_id, ""), RateGate(key(run_id, ""))  # a telemetry flood dropped before it is decoded
        session.declare_subscriber(key(run_id, "telemetry/**"),
                                   lambda s: gate.allow(str(s.key_expr), time.monotonic())
                                   and _on_telemetry(s, run, telemetry, prefix))
        for topic in EVENT_TOPICS:
            session.declare_subscriber(key(run_id, topic), lambda s: _on_event(s, run))
        if any(o.phase == Phase.EXECUTE for o in scenario.outages):
            session.declare_subscriber(key(run_id, "pdc"), lambda s: _on_pdc(s, run))
        import zenoh

        remote_drop = {"congestion_control": zenoh.CongestionControl.DROP, "allowed_destination": zenoh.Locality.REMOTE}
        pacer = Pacer()  # its puts on its capped keys never closer than the router lets through (shells.pacing)
        run.publisher = PacedPublisher(session.declare_publisher(key(run_id, f"events/{ORCHESTRATOR}"), **remote_drop),
                                       f"events/{ORCHESTRATOR}", pacer)
        run.status = PacedPublisher(session.declare_publisher(key(run_id, f"telemetry/{ORCHESTRATOR}"), **remote_drop),
                                    f"telemetry/{ORCHESTRATOR}", pacer)
        progress.attach(run_id)
        if progress.wants_liveliness:  # the live view: the liveliness of every process
            session.liveliness().declare_subscriber(key(run_id, "alive/**"), lambda s: _on_alive(s, run_id, progress),
                                                    history=True)
        result.model_source = drive(scenario, out, run, retrain=retrain, cache=cache, say=progress.say, event=run.event)
        result.wall_s = run.wall_s
        result.code = 0
        result.startup_s = _startup_s(out, run.execute_started if scenario.training is not None else t_command)
    except PhaseFailed as exc:
        result.code, result.reason = exc.code, exc.reason
    except _Interrupted as exc:
        result.code, result.reason = 130, f"interrupted ({exc})"
    except KeyboardInterrupt:
        result.code, result.reason = 130, "interrupted (SIGINT)"
    except (RouterError, RemoteError) as exc:
        result.code, result.reason = 1, str(exc)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        progress.close()
        try:
            if run is not None and run.group is not None:
                run.stop_group(run.group)
            if run is not None:
                run.stop_group(router)
            else:
                for _, line in router.stop_all():
                    progress.say(line)
        finally:
            if forks is not None:
                forks.close()
            if run is not None and isinstance(run.launcher, RemoteLauncher):
                run.launcher.close()
            if session is not None:
                session.close()
            remove_secrets(out)
    fatal = [u for u in (run.unkillable if run is not None else []) if u["process"] in (ROUTER, PLANT)]
    if fatal and result.code != 130:
        result.code = 1
        result.reason = result.reason or f"the {'Zenoh router' if fatal[0]['process'] == 'router' else 'plant'} " \
                                         f"(pid {fatal[0]['pid']}) could not be stopped: {fatal[0]['what']}"
    write_outcome(out, result, run)
    write_telemetry(out, telemetry)
    result.steps_per_s = _steps_per_s(telemetry.get(PLANT, {}))
    if result.code == 0:
        result.metrics = finish_run_dir(out, scenario, grid_model(scenario).case, take_run_events(out, run.events),
                                        telemetry, cache)
    return result


def write_outcome(out: Path, result: UpResult, run: Run | None) -> None:
    """``outcome.json``, whatever the end: the exit code and reason, the processes called
    hung, those left behind unkillable, and per phase and process (``execute/plant``) the
    heartbeats heard, the longest silence between two of them and the longest time from a
    (re)start to the first (wall s)."""
    events = run.events if run is not None else []
    dog = run.watchdog if run is not None else None
    doc = {"code": result.code, "reason": result.reason,
           "hung": [{k: e.get(k) for k in ("process", "phase", "what", "t")} for e in events
                    if e.kind == "process_hung"],
           "unkillable": run.unkillable if run is not None else [],
           "heartbeats": {n: {"beats": dog.beats[n], "max_gap_s": round(dog.gaps.get(n, 0.0), 3),
                              "first_s": round(dog.firsts.get(n, 0.0), 3)}
                          for n in sorted(dog.beats)} if dog is not None else {}}
    rundir.write_outcome(out, doc)


def _steps_per_s(plant: dict) -> float | None:
    """The plant's mean stepping rate of the execute phase, from its last telemetry (sent as
    it leaves): steps over the wall time since it began stepping."""
    start, end, steps = plant.get("started_wall"), plant.get("wall_time"), plant.get("step")
    if isinstance(start, (int, float)) and isinstance(end, (int, float)) and isinstance(steps, int) and end > start:
        return steps / (end - start)
    return None


def _finish_collect(out: Path, scenario: Scenario, training_run: int = 0) -> None:
    """The training run's resolved scenario and events next to its trajectory."""
    finish_collect(out, scenario.training_scenario(training_run).to_dict())


def _run_phase(run: Run, phase: str) -> None:
    """Start the phase's processes, supervise them until its main role is done, stop them.
    Raises PhaseFailed (or an interrupt) otherwise."""
    for attempt in range(MAX_PHASE_RESTARTS + 1):
        try:
            _run_phase_once(run, phase)
            return
        except RestartPhase as again:
            run.stop_group(run.group)
            run.group = None
            if attempt == MAX_PHASE_RESTARTS:
                raise PhaseFailed(1, f"{again} (the {phase} phase was already restarted {attempt} times)") from None
            what = f"{again}: the {phase} phase starts again"
            run.event({"t": None, "step": None, "kind": "phase_restarted", "what": what, "phase": phase,
                       "wall_time": time.time()})
            run.progress.say(what)


def _run_phase_once(run: Run, phase: str) -> None:
    names = phase_roles(phase, run.scenario)
    run.group = group = Group(logs_dir(run.out, phase), run.launcher)
    supervisor = _supervisor(run, group, phase, names[0])
    for name in names:  # a remote role through its host's launcher (runs.remote)
        supervisor.start(name)
    _write_processes(run, phase)
    supervisor.supervise()
    group.wait_all(DRAIN_S)
    run.stop_group(group)
    run.group = None


PDC_KINDS = kinds_for_topic("pdc")


def _on_pdc(sample, run: Run) -> None:
    """The step of the plant's latest ``pdc`` frame: the clock of the execution's outages."""
    try:
        msg = wire.decode(sample.payload.to_bytes(), PDC_KINDS)
    except wire.DecodeError:  # not ours to judge: the center rejects and counts bad frames
        return
    if isinstance(msg.step, int):
        run.sim_step = msg.step


def _sim_time(run: Run) -> float | None:
    """Simulated s of the latest ``pdc`` frame, None before the first."""
    return None if run.sim_step is None else run.sim_step * run.scenario.plant.dt


def _rounds_done(run: Run) -> int:
    return rounds_done(run.out)


def _supervisor(run: Run, group: Group, phase: str, main: str) -> Supervisor:
    """The supervision of ``group``, the processes of ``phase``, wired to ``run``."""
    hooks = RunHooks(
        event=run.event, publish_status=lambda: run.publish_status(phase),
        processes_changed=lambda: _write_processes(run, phase),
        left_behind=lambda name, line: run.left_behind(group, name, line, phase),
        router_up=run.router_up, plant_t=lambda: run.plant_t, sim_step=lambda: run.sim_step,
        sim_time=lambda: _sim_time(run), rounds_done=lambda: _rounds_done(run),
        plant_reason=lambda: _plant_reason(phase_dir(run.out, phase)))
    return Supervisor(group, phase, main, argv=lambda name, resume: run.argv(name, phase, resume), secret=run.secret,
                      watchdog=run.watchdog, plan=run.plan, router=run.router.procs.get(ROUTER),
                      router_at=run.endpoint, hooks=hooks, progress=run.progress, disturbed=run.disturbed)


def _supervise(run: Run, group: Group, phase: str, main: str) -> None:
    """Supervise ``group`` (already started) until ``main`` exits 0: ``Supervisor.supervise``."""
    _supervisor(run, group, phase, main).supervise()


def _startup_s(out: Path, t_command: float) -> float | None:
    """Wall s from ``t_command`` (epoch s) until the execution's plant began stepping."""
    started = read_plant_result(out).get("started_wall")
    return started - t_command if isinstance(started, (int, float)) else None


class RouterError(RuntimeError):
    pass


def _start_router(group: Group, secrets: Secrets | None) -> str:
    """The embedded router on a free loopback port; with ``secrets``, authenticated and
    access-controlled (the secrets reach it through a pipe)."""
    for _ in range(3):
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        proc = group.start(ROUTER, [sys.executable, "-m", "fedgrid.testbed.shells.router", "--listen", endpoint],
                           None if secrets is None else ("--secrets-fd", secrets.to_json()))
        end = time.monotonic() + ROUTER_START_S
        while time.monotonic() < end and proc.poll() is None:
            if port_accepts(port):
                return endpoint
            time.sleep(0.05)
        if proc.poll() is None:
            break
        del group.procs[ROUTER]  # the port was taken meanwhile: try another
    raise RouterError("the Zenoh router did not start (see logs/router.log)")


def _on_telemetry(sample, run: Run, telemetry: dict, prefix: str) -> None:
    """A process's telemetry (its heartbeat): believed only for the process that owns its key
    (``telemetry/<role>``: the router lets only that user put there), whatever its body says."""
    role = str(sample.key_expr).removeprefix(prefix).removeprefix("telemetry/")
    try:
        msg = wire.decode(sample.payload.to_bytes(), frozenset({"telemetry"}))
    except wire.DecodeError:
        return
    if msg.body["role"] != role or not sender_ok(f"telemetry/{role}", msg.src):
        return  # another process's name in it: a liar's
    stats = msg.body["stats"]
    pid = stats.get("pid")
    run.watchdog.heard(role, pid if isinstance(pid, int) else None, time.monotonic(), run.current)
    telemetry[role if run.current == Phase.EXECUTE else f"{run.current}/{role}"] = stats
    if role == PLANT:
        run.plant_t = stats.get("t")
    run.progress.on_telemetry(role, stats)


def _on_event(sample, run: Run) -> None:
    """A role's event on the bus, for the observers (each role records its own events in
    the run directory, ``rundir.write_role_outputs``)."""
    try:
        msg = wire.decode(sample.payload.to_bytes(), frozenset({"event"}))
    except wire.DecodeError:
        return
    run.progress.on_event(msg.body["kind"], msg.body["what"], msg.t)


def _on_alive(sample, run_id: str, progress: RunObserver) -> None:
    import zenoh

    progress.on_alive(str(sample.key_expr)[len(key(run_id, "alive/")):], sample.kind == zenoh.SampleKind.PUT)


def _write_processes(run: Run, phase: str) -> None:
    """``processes.json``: the run id, the router endpoint, the phase and the PID of every
    process (rewritten when a phase starts or a process is restarted)."""
    pids = {name: p.pid for name, p in run.router.procs.items()}
    if run.forks is not None:
        pids["forkserver"] = run.forks.pid
    remote = {}
    if run.group is not None:
        for name, p in run.group.procs.items():
            if hasattr(p, "host"):  # on another host: its PID there, and its launcher
                remote[name] = {"host": p.host, "pid": p.pid}
            else:
                pids[name] = p.pid
    info = {"run_id": run.run_id, "endpoint": run.endpoint, "secure": run.secrets is not None, ORCHESTRATOR: os.getpid(),
            "phase": phase, "pids": pids, "remote": remote}
    write_processes(run.out, info)


def _plant_reason(out: Path) -> str | None:
    """Why the plant failed, from the ``plant_result.json`` it wrote in ``out``."""
    return read_plant_result(out).get("reason")
