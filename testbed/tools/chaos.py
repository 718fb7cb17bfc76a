"""``testbed chaos``: run a scenario many times under ``testbed up``, signal one process of
the group at a random moment of a random phase in each run, and check invariants.

Trial 0 is the baseline (the steady-state hypothesis): the scenario once, no signal (with
``--retrain`` if it has a training section, so that collect and train happen), which must
itself hold every invariant. It gives each phase's duration (seconds from the first time
``processes.json`` shows the phase to the next phase's start, or the command's end) and the
wall time W0 that bounds every trial (see ``hang_bound``). Trials 1..N each draw, from their
own ``random.Random(f"{seed}:{index}")``, a phase, then ``per_trial`` shots: a victim (the
router or a role of the phase, filtered by ``--roles``), a signal and a moment, a fraction in
[0, 0.9) of the phase's baseline duration; so ``--seed S --trial I`` replays trial I (the
same phase, victims, signals and fractions; the moments in seconds scale with the replay's
own baseline). The signals (``--signals``, default ``kill,stop,term``): ``kill`` SIGKILL,
``stop`` SIGSTOP, ``term`` SIGTERM, and the hangs that leave the process up: ``freeze``
(the cgroup freezer, as ``docker pause``: v1 where mounted and writable, state ``D``, else
v2; skipped with the reason where neither is), ``deadlock`` (SIGUSR1: its main thread
blocks, state ``S``) and ``spin`` (SIGUSR2: a busy loop, state ``R``); see
``testbed.shells.procutil`` and ``testbed.shells.freezer``. A frozen process is thawed once
``testbed up`` has returned (a pending SIGKILL then ends it), before the survivors are
checked.

Invariants of every run (``check_*``, pure; each failure a short string): it ended within
the bound; exit 0 or 1, with 1 a last stderr line ``testbed up failed: <reason>``, no
Traceback in its output; the expected outcome (a signal that reached the router or the plant
ends the run with exit 1 and a reason naming it; any other victim, or a missed shot, leaves
exit 0); nobody but a victim called hung (``outcome.json``); no process of the group left
(pid and start time); the router's port free;
``fl_rounds.jsonl`` rounds exactly 1..n (n = ``federation.rounds`` with exit 0); the
checkpoint's round and history agree with it, and with exit 0 ``model.npz`` has the
checkpoint's parameters; ``testbed report`` reads the run directory (exit 0, or 2 after a
failed run, never a Traceback).

The shell (``run_up``) starts ``testbed up`` in its own session, watches its
``processes.json`` every ``POLL_S`` and sends the signals with ``os.kill``; a run that
outlives the bound, or Ctrl-C of ``testbed chaos``, is stopped (SIGTERM to the orchestrator,
SIGKILL after ``STOP_GRACE_S``, then SIGKILL to every recorded process of the group still
alive, by pid and start time).
"""

from __future__ import annotations

import fnmatch
import json
import os
import random
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fedgrid.testbed.contracts.rundir import default_run_dir
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.shells import freezer, procutil
from fedgrid.testbed.shells.phase_roles import phase_roles, phases
from fedgrid.testbed.shells.phase_roles import phases as phases_of
from fedgrid.testbed.shells.procutil import DEADLOCK_SIGNAL, SPIN_SIGNAL, proc_stat

FREEZE = "freeze"  # not a signal: the cgroup freezer
SIGNALS = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP, "term": signal.SIGTERM, FREEZE: None,
           "deadlock": DEADLOCK_SIGNAL, "spin": SPIN_SIGNAL}
DEFAULT_SIGNALS = ("kill", "stop", "term")
FATAL_VICTIMS = ("router", "plant")  # their loss ends the run (exit 1); any other is an outage
MOMENT_FRACTION = 0.9  # a shot lands in the first 90 % of its phase's baseline duration
POLL_S = 0.05  # s between reads of processes.json
STOP_GRACE_S = 15.0  # s between SIGTERM and SIGKILL of a hung orchestrator
SETTLE_S = 5.0  # s the group's processes and the router's port get to go after the end
REPORT_TIMEOUT_S = 120.0  # s for `testbed report`
BASELINE_BOUND_S = 1800.0  # s: the baseline's own hang bound (W0 is not known yet)
REASON_PREFIX = "testbed up failed:"


class ChaosError(ValueError):
    """Bad arguments (one line; the command exits 2)."""


# --- the plan (pure) ----------------------------------------------------------------------------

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
        names = tuple(n for n in ("router", *phase_roles(phase, scenario))
                      if any(fnmatch.fnmatchcase(n, p) for p in patterns))
        if names:
            out[phase] = names
    if not out:
        raise ChaosError(f"--roles {roles!r} matches no process of {scenario.name} "
                         f"(router, plant, center, aggregator, agent/{scenario.agents[0]}..agent/{scenario.agents[-1]})")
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


# --- the invariants (pure) ----------------------------------------------------------------------

def failure_reason(stderr: str) -> str | None:
    """The reason of ``testbed up failed: <reason>``, if that is stderr's last non-empty line."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    if lines and lines[-1].startswith(REASON_PREFIX):
        return lines[-1][len(REASON_PREFIX):].strip()
    return None


def check_hang(hung: bool, bound: float) -> list[str]:
    """``hung``: the run outlived ``bound`` seconds and was stopped."""
    return [f"hang: not ended within {bound:.0f} s (stopped)"] if hung else []


def check_exit(code: int | None, stdout: str, stderr: str) -> list[str]:
    """Exit 0 or 1; with 1, a final one-line reason; no Traceback anywhere."""
    out = []
    if code not in (0, 1):
        out.append(f"exit code {code} (expected 0 or 1)")
    if code == 1 and failure_reason(stderr) is None:
        out.append(f"exit 1 without a last stderr line '{REASON_PREFIX} <reason>'")
    out += [f"a Traceback in the {name}" for name, text in (("stdout", stdout), ("stderr", stderr)) if "Traceback" in text]
    return out


def expected_code(fired: list[str]) -> int:
    """1 if a signal reached the router or the plant (``fired``: the victims actually
    signalled), else 0."""
    return 1 if any(v in FATAL_VICTIMS for v in fired) else 0


def check_outcome(code: int | None, reason: str | None, fired: list[str], after_end: list[str] = ()) -> list[str]:
    """The run's end agrees with what was signalled (see ``expected_code``); with exit 1 the
    reason names the router or the plant that was signalled. ``after_end``: victims signalled
    once the plant had written its result in the last phase (the run's outcome was in: exit 0
    or 1 are both right, 1 naming the victim)."""
    if code not in (0, 1):
        return []  # check_exit says so
    want = expected_code(fired)
    late = [v for v in after_end if v in FATAL_VICTIMS]
    if code == 0 and want == 1 and late and expected_code([v for v in fired if v not in late]) == 0:
        return []
    if code != want:
        what = ", ".join(fired) if fired else "nothing"
        return [f"exit {code} after signalling {what} (expected {want})" + (f": {reason}" if reason else "")]
    fatal = [v for v in dict.fromkeys(fired) if v in FATAL_VICTIMS]
    if fatal and not any(re.search(rf"\b{v}\b", reason or "") for v in fatal):
        return [f"the reason does not name the {' or the '.join(fatal)}: {reason!r}"]
    return []


def check_blame(hung: list[str], fired: list[str]) -> list[str]:
    """``hung``: the processes ``testbed up`` called hung (``outcome.json``); each must be one
    that was signalled: a healthy process, a peer of the victim included, is never blamed."""
    wrong = [n for n in dict.fromkeys(hung) if n not in fired]
    victims = f"only {', '.join(dict.fromkeys(fired))} was" if fired else "nothing was"
    return [f"{n} called hung, but {victims} signalled" for n in wrong]


def check_survivors(alive: list[tuple[int, str]]) -> list[str]:
    """``alive``: (pid, name) of the group's processes still there after the end."""
    return [f"survivor: {name} (pid {pid})" for pid, name in alive]


def check_port(port: int | None, free: bool) -> list[str]:
    return [] if port is None or free else [f"router port {port} still bound"]


def read_rounds(text: str) -> tuple[list[dict], list[str]]:
    """The records of ``fl_rounds.jsonl`` and a failure per unreadable line."""
    records, failures = [], []
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            int(rec["round"])
        except (ValueError, TypeError, KeyError):
            failures.append(f"fl_rounds.jsonl line {i} unreadable: {line[:60]!r}")
            continue
        records.append(rec)
    return records, failures


def check_rounds(records: list[dict], expected: int | None = None) -> list[str]:
    """Rounds exactly 1..n, in order, no duplicate; n == ``expected`` if given."""
    rounds = [int(r["round"]) for r in records]
    out = []
    dups = sorted({r for r in rounds if rounds.count(r) > 1})
    if dups:
        out.append(f"fl_rounds.jsonl: duplicate rounds {dups}")
    if rounds != list(range(1, len(rounds) + 1)):
        out.append(f"fl_rounds.jsonl: rounds {_short(rounds)}, expected 1..{len(rounds)} in order")
    if expected is not None and len(rounds) != expected:
        out.append(f"fl_rounds.jsonl: {len(rounds)} rounds, expected {expected}")
    return out


def check_checkpoint(ck_round: int, ck_history: list[dict], records: list[dict],
                     ck_params: dict | None = None, model_params: dict | None = None) -> list[str]:
    """The checkpoint's round and history (round, participants) agree with ``fl_rounds.jsonl``
    (``records``); if ``model_params`` is given (``model.npz`` of a run that exited 0), it
    equals the checkpoint's parameters ``ck_params`` (both keyed without the ``p/``)."""

    out = []
    if ck_round != len(records):
        out.append(f"checkpoint at round {ck_round}, fl_rounds.jsonl has {len(records)}")
    seen = [(int(r["round"]), list(r["participants"])) for r in ck_history]
    logged = [(int(r["round"]), list(r.get("participants", []))) for r in records]
    if seen != logged:
        out.append("checkpoint history differs from fl_rounds.jsonl (round, participants)")
    if model_params is not None and ck_params is not None:
        same = model_params.keys() == ck_params.keys() and all(
            np.array_equal(model_params[k], ck_params[k]) for k in model_params)
        if not same:
            out.append("model.npz parameters differ from the checkpoint's")
    return out


def check_report(run_code: int | None, report_code: int | None, output: str) -> list[str]:
    """``testbed report``: exit 0 after a run that exited 0; 0 or 2 otherwise; never a
    Traceback. ``report_code`` None: it did not finish within REPORT_TIMEOUT_S."""
    if report_code is None:
        return [f"testbed report did not finish within {REPORT_TIMEOUT_S:.0f} s"]
    out = []
    allowed = (0,) if run_code == 0 else (0, 2)
    if report_code not in allowed:
        out.append(f"testbed report exited {report_code} (expected {' or '.join(map(str, allowed))})")
    if "Traceback" in output:
        out.append("a Traceback in testbed report")
    return out


def _short(values: list, n: int = 12) -> str:
    return str(values) if len(values) <= n else f"{values[:n]}..."


# --- processes ----------------------------------------------------------------------------------

def start_time(pid: int) -> int | None:
    """The start time of live process ``pid`` (field 22 of /proc/PID/stat, clock ticks after
    boot), or None if it is gone or a zombie."""
    fields = proc_stat(pid)
    return None if not fields or fields[0] == "Z" else int(fields[19])


def alive_of(seen: dict[tuple[int, int], str]) -> list[tuple[int, str]]:
    """(pid, name) of the recorded (pid, start time) pairs whose process still runs."""
    return [(pid, name) for (pid, st), name in seen.items() if start_time(pid) == st]


def port_free(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def endpoint_port(endpoint: str | None) -> int | None:
    """The port of ``tcp/127.0.0.1:PORT``."""
    m = re.search(r":(\d+)$", endpoint or "")
    return int(m.group(1)) if m else None


def wait_until(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= end:
            return False
        time.sleep(POLL_S)
    return True


@dataclass
class RunRecord:
    """What one ``testbed up`` did, as seen from outside. Times in seconds after its start."""

    run_dir: Path
    code: int | None = None
    wall_s: float = 0.0
    hung: bool = False
    phase_starts: dict[str, float] = field(default_factory=dict)
    shots: list[dict] = field(default_factory=list)  # per shot: victim, signal, moment_s, sent, missed, pid
    frozen: list = field(default_factory=list)  # freezer.Frozen handles, thawed when testbed up has returned
    seen: dict[tuple[int, int], str] = field(default_factory=dict)  # (pid, start time) -> name
    endpoint: str | None = None
    stdout: str = ""
    stderr: str = ""

    @property
    def fired(self) -> list[str]:
        return [s["victim"] for s in self.shots if s["sent"]]

    @property
    def after_end(self) -> list[str]:
        return [s["victim"] for s in self.shots if s["sent"] and s.get("after_end")]

    @property
    def reason(self) -> str | None:
        return failure_reason(self.stderr)

    def read_output(self) -> None:
        """The command's stdout and stderr from the run directory (kept here: a passing
        trial's directory is deleted)."""
        for name in ("stdout", "stderr"):
            try:
                setattr(self, name, (self.run_dir / f"up_{name}.txt").read_text(errors="replace"))
            except OSError:
                pass


class _Watch:
    """The run's ``processes.json``, read every poll: phases, pids (with start times)."""

    def __init__(self, run_dir: Path, record: RunRecord, orchestrator: int):
        self.file, self.record, self.orchestrator = run_dir / "processes.json", record, orchestrator
        self.info: dict | None = None
        self._remember(orchestrator, "orchestrator")

    def _remember(self, pid: int, name: str) -> None:
        st = start_time(pid)
        if st is not None:
            self.record.seen.setdefault((pid, st), name)

    def poll(self, t: float) -> None:
        try:
            info = json.loads(self.file.read_text())
        except (OSError, ValueError):
            return
        if info.get("orchestrator") != self.orchestrator:
            return  # not this run's
        self.info = info
        self.record.endpoint = info.get("endpoint")
        self.record.phase_starts.setdefault(info.get("phase"), t)
        for name, pid in info.get("pids", {}).items():
            self._remember(int(pid), name)

    def fire(self, phase: str, shot: Shot) -> dict:
        """Send ``shot`` to its victim's current process; the shot's record."""
        rec = {"victim": shot.victim, "signal": shot.signal, "moment_s": round(shot.moment, 3),
               "sent": False, "missed": None, "pid": None}
        info = self.info or {}
        pid = info.get("pids", {}).get(shot.victim)
        if info.get("phase") != phase:
            rec["missed"] = f"the {phase} phase was over"
        elif pid is None:
            rec["missed"] = f"no {shot.victim} in processes.json"
        elif start_time(pid) not in [st for (p, st), n in self.record.seen.items() if p == pid and n == shot.victim]:
            rec["missed"] = "process already gone"
        else:
            rec["pid"] = pid
            if phase == "execute" and (self.file.parent / "plant_result.json").exists():
                rec["after_end"] = True  # the plant has finished: the run's outcome is in
            try:
                if shot.signal == FREEZE:
                    self.record.frozen.append(freezer.freeze(pid))
                else:
                    os.kill(pid, SIGNALS[shot.signal])
                rec["sent"] = True
            except ProcessLookupError:
                rec["missed"] = "process already gone"
            except RuntimeError as exc:  # the freezer: the process went meanwhile, or no cgroup for it
                rec["missed"] = str(exc)[:120]
        return rec


def thaw_all(record: RunRecord) -> None:
    """Thaw every process the run froze (a SIGKILL sent meanwhile then ends it)."""
    for handle in record.frozen:
        handle.thaw()


def up_argv(scenario_file: Path, run_dir: Path, retrain: bool) -> list[str]:
    return [sys.executable, "-m", "fedgrid.testbed.tools.cli", "up", str(scenario_file), "--out", str(run_dir),
            *(["--retrain"] if retrain else [])]


def run_up(argv: list[str], run_dir: Path, trial: Trial | None, bound: float) -> RunRecord:
    """Run ``testbed up`` (``argv``) into ``run_dir``, carrying out ``trial``'s shots; stop it
    after ``bound`` seconds (a hang). Ctrl-C stops it the same way and is re-raised."""
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a fresh directory: nothing of an earlier run is read as this one's
    run_dir.mkdir(parents=True)
    record = RunRecord(run_dir)
    pending = list(trial.shots) if trial else []
    t0 = time.monotonic()
    with open(run_dir / "up_stdout.txt", "wb") as out, open(run_dir / "up_stderr.txt", "wb") as err:
        proc = subprocess.Popen(argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL, start_new_session=True)
    watch = _Watch(run_dir, record, proc.pid)
    try:
        while proc.poll() is None:
            t = time.monotonic() - t0
            watch.poll(t)
            start = record.phase_starts.get(trial.phase) if trial else None
            while pending and start is not None and t >= start + pending[0].moment:
                record.shots.append(watch.fire(trial.phase, pending.pop(0)))
            if t > bound:
                record.hung = True
                stop_run(proc, record)
                break
            time.sleep(POLL_S)
    except KeyboardInterrupt:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # the stop itself must not be cut short
        try:
            stop_run(proc, record)
        finally:
            signal.signal(signal.SIGINT, old)
        raise
    finally:
        thaw_all(record)  # testbed up has returned (or was stopped): nothing stays frozen
    record.wall_s = time.monotonic() - t0
    record.read_output()
    record.code = procutil.reap(proc, STOP_GRACE_S)  # it has exited (poll() said so, or stop_run stopped it)
    watch.poll(record.wall_s)
    for shot in pending:
        never = trial.phase not in record.phase_starts
        record.shots.append({"victim": shot.victim, "signal": shot.signal, "moment_s": round(shot.moment, 3),
                             "sent": False, "pid": None,
                             "missed": f"the {trial.phase} phase never began" if never else "the run ended first"})
    return record


def stop_run(proc: subprocess.Popen, record: RunRecord) -> None:
    """SIGTERM the orchestrator, SIGKILL it after STOP_GRACE_S, then SIGKILL every recorded
    process of the group still alive (by pid and start time)."""
    thaw_all(record)  # a frozen child must be able to die
    if proc.poll() is None:
        procutil.stop(proc, STOP_GRACE_S)
    kill_survivors(record)


def kill_survivors(record: RunRecord) -> None:
    """SIGKILL every recorded process of the group still alive; wait (up to SETTLE_S) until
    they are gone."""
    for pid, _ in alive_of(record.seen):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    wait_until(lambda: not alive_of(record.seen), SETTLE_S)


# --- checking one run ---------------------------------------------------------------------------

def check_run(record: RunRecord, scenario: Scenario, bound: float) -> list[str]:
    """Every invariant of the module docstring for one finished (or stopped) run."""
    failures = check_hang(record.hung, bound)
    if not record.hung:
        failures += check_exit(record.code, record.stdout, record.stderr)
        failures += check_outcome(record.code, record.reason, record.fired, record.after_end)
    try:
        wait_until(lambda: not alive_of(record.seen), SETTLE_S)
        failures += check_survivors(alive_of(record.seen))
    finally:
        kill_survivors(record)  # none may be left for the next trial, nor after Ctrl-C
    port = endpoint_port(record.endpoint)
    failures += check_port(port, port is None or wait_until(lambda: port_free(port), SETTLE_S))
    if not record.hung:
        failures += check_files(record.run_dir, record.code, scenario, record.fired)
        failures += report_failures(record.run_dir, record.code, record.stdout)
    return failures


def check_files(run_dir: Path, code: int | None, scenario: Scenario, fired: list[str] = ()) -> list[str]:
    """``outcome.json`` (nobody but the victims ``fired`` called hung), ``fl_rounds.jsonl``,
    ``checkpoint.npz`` and ``model.npz`` of a run directory."""

    rounds_file, ck_file, model_file = (run_dir / n for n in ("fl_rounds.jsonl", "checkpoint.npz", "model.npz"))
    try:
        outcome = json.loads((run_dir / "outcome.json").read_text())
        blame = check_blame([h["process"] for h in outcome["hung"]], list(fired))
    except (OSError, ValueError, KeyError, TypeError):
        blame = ["outcome.json missing or unreadable"]
    return blame + _check_fl_files(rounds_file, ck_file, model_file, code, scenario)


def _check_fl_files(rounds_file: Path, ck_file: Path, model_file: Path, code: int | None,
                    scenario: Scenario) -> list[str]:
    failures, records = [], []
    if rounds_file.exists():
        records, failures = read_rounds(rounds_file.read_text())
        want = scenario.federation.rounds if code == 0 and scenario.training is not None else None
        failures += check_rounds(records, want)
    if ck_file.exists():
        try:
            with np.load(ck_file) as ck:
                ck_round, history = int(ck["__round__"]), json.loads(str(ck["__history__"]))
                ck_params = {k[2:]: ck[k] for k in ck.files if k.startswith("p/")}
            model = None
            if code == 0 and model_file.exists():
                with np.load(model_file) as m:
                    model = {k[2:]: m[k] for k in m.files if k.startswith("p/")}
        except Exception as exc:  # a damaged file is a finding, not a crash of the harness
            return failures + [f"checkpoint.npz or model.npz unreadable: {type(exc).__name__}: {exc}"]
        failures += check_checkpoint(ck_round, history, records, ck_params, model)
    return failures


def report_failures(run_dir: Path, code: int | None, up_stdout: str = "") -> list[str]:
    """Run ``testbed report RUN_DIR`` and check it (``check_report``). After a run that exited
    0, ``testbed up`` has already drawn the same report (its ``report: <path>`` line, the file
    there): that is the check, and the drawing is not repeated (it costs a trial seconds)."""
    line = f"report: {run_dir / 'report.md'}"
    if code == 0 and line in up_stdout and (run_dir / "report.md").exists():
        return []
    try:
        r = subprocess.run([sys.executable, "-m", "fedgrid.testbed.tools.cli", "report", str(run_dir)], capture_output=True,
                           text=True, timeout=REPORT_TIMEOUT_S, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return check_report(code, None, "")
    return check_report(code, r.returncode, r.stdout + r.stderr)


# --- the command --------------------------------------------------------------------------------

@dataclass
class Result:
    """One run's row of the summary (trial 0 is the baseline)."""

    index: int
    phase: str | None
    record: RunRecord
    failures: list[str]
    replay: str | None = None

    @property
    def ok(self) -> bool:
        return not self.failures

    def to_json(self) -> dict:
        r = self.record
        return {"index": self.index, "phase": self.phase, "shots": [dict(s) for s in r.shots],
                "exit_code": r.code, "reason": r.reason, "wall_s": round(r.wall_s, 2),
                "hung": r.hung, "invariant_failures": self.failures, "run_dir": str(r.run_dir), "replay": self.replay}


def outcome_text(result: Result, width: int = 60) -> str:
    r = result.record
    if r.hung:
        return "hang"
    text = f"{r.code}" + (f": {r.reason}" if r.reason else "")
    return text if len(text) <= width else text[:width - 3] + "..."


def markdown_table(results: list[Result]) -> str:
    rows = ["| trial | phase | victim | signal | moment (s) | outcome | wall (s) | invariants |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for res in results:
        shots = res.record.shots
        victim = ", ".join(s["victim"] + ("" if s["sent"] else " (missed)") for s in shots) or "-"
        sig = ", ".join(s["signal"] for s in shots) or "-"
        moment = ", ".join(f"{s['moment_s']:.2f}" for s in shots) or "-"
        inv = "ok" if res.ok else "; ".join(res.failures)
        label = "0 (baseline)" if res.index == 0 else str(res.index)
        rows.append(f"| {label} | {res.phase or '-'} | {victim} | {sig} | {moment} | "
                    f"{outcome_text(res).replace('|', '/')} | {res.record.wall_s:.1f} | {inv.replace('|', '/')} |")
    return "\n".join(rows)


def trial_line(res: Result) -> str:
    what = ", ".join(f"{s['signal']} {s['victim']} at {s['moment_s']:.2f} s" + ("" if s["sent"] else
                     f" (missed: {s['missed']})") for s in res.record.shots) or "no signal"
    name = "baseline" if res.index == 0 else f"trial {res.index} ({res.phase})"
    outcome = outcome_text(res) if res.record.hung else f"exit {outcome_text(res)}"
    return (f"{name}: {what}: {outcome}, {res.record.wall_s:.1f} s: "
            + ("ok" if res.ok else "FAILED: " + "; ".join(res.failures)))


def replay_command(scenario_file: str, seed: int, index: int, signals: tuple[str, ...], roles: str | None,
                   per_trial: int, out: Path, only_phases: str | None = None) -> str:
    parts = ["testbed", "chaos", scenario_file, "--seed", str(seed), "--trial", str(index)]
    if only_phases is not None:
        parts += ["--phases", only_phases]
    if signals != DEFAULT_SIGNALS:
        parts += ["--signals", ",".join(signals)]
    if roles is not None:
        parts += ["--roles", roles]
    if per_trial != 1:
        parts += ["--per-trial", str(per_trial)]
    parts += ["--out", str(out / f"replay-{index:03d}")]
    return " ".join(shlex.quote(p) for p in parts)


def run_chaos(scenario_file: str, scenario: Scenario, trials: int | None = None, seed: int = 0,
              signals: str | None = None, roles: str | None = None, per_trial: int = 1, out: Path | None = None,
              only: int | None = None, keep: bool = False, say=print, only_phases: str | None = None) -> int:
    """``testbed chaos``: the baseline, then trials 1..``trials`` (or only trial ``only``);
    writes ``OUT/chaos.json`` and ``OUT/chaos.md``. Returns the exit code: 0 if every run held
    every invariant, 1 otherwise, 130 on Ctrl-C (after the summary of what finished). Raises
    ChaosError on bad arguments."""

    sigs = parse_signals(signals)
    if FREEZE in sigs:
        version, why = freezer.available()
        if version is None:
            sigs = tuple(s for s in sigs if s != FREEZE)
            say(f"freeze skipped: {why}")
            if not sigs:
                raise ChaosError(f"--signals: freeze is not available here ({why}) and no other signal is left")
    victims = victims_by_phase(scenario, roles, only_phases)
    if only is None and (trials is None or trials < 1):
        raise ChaosError("--trials: expected a number of trials >= 1 (or --trial I to replay one)")
    if only is not None and only < 1:
        raise ChaosError(f"--trial: expected a trial number >= 1, found {only}")
    if per_trial < 1:
        raise ChaosError(f"--per-trial: expected a number of signals >= 1, found {per_trial}")
    out = Path(out) if out else default_run_dir(scenario.name, Path("logs") / "chaos")
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    scenario_path = Path(scenario_file).resolve()
    training = scenario.training is not None
    phases = phases_of(scenario)
    results: list[Result] = []
    meta = {"scenario": scenario_file, "name": scenario.name, "seed": seed, "signals": list(sigs), "roles": roles,
            "phases": only_phases,
            "per_trial": per_trial, "bound_s": None, "baseline": None}
    interrupted = False
    try:
        say(f"baseline: {scenario.name} once without signals (bound {BASELINE_BOUND_S:.0f} s)")
        rec = run_up(up_argv(scenario_path, runs / "trial-000", training), runs / "trial-000", None, BASELINE_BOUND_S)
        durations = phase_durations(rec.phase_starts, rec.wall_s)
        failures = check_run(rec, scenario, BASELINE_BOUND_S)
        failures += [f"processes.json never showed the {p} phase" for p in phases if p not in durations]
        results.append(Result(0, None, rec, failures))
        meta["baseline"] = {"wall_s": round(rec.wall_s, 2), "phase_durations_s": {p: round(d, 2) for p, d in durations.items()}}
        say(trial_line(results[-1]))
        if results[-1].ok:
            bound = hang_bound(rec.wall_s, scenario)
            meta["bound_s"] = round(bound, 1)
            say("phases: " + ", ".join(f"{p} {durations[p]:.1f} s" for p in phases) + f"; bound {bound:.0f} s per trial")
            indices = [only] if only is not None else range(1, trials + 1)
            for i in indices:
                trial = plan_trial(seed, i, phases, durations, victims, sigs, per_trial)
                run_dir = runs / f"trial-{i:03d}"
                rec = run_up(up_argv(scenario_path, run_dir, trial.phase != "execute"), run_dir, trial, bound)
                res = Result(i, trial.phase, rec, check_run(rec, scenario, bound),
                             replay_command(scenario_file, seed, i, sigs, roles, per_trial, out, only_phases))
                results.append(res)
                say(trial_line(res))
                if res.ok and not keep:
                    shutil.rmtree(run_dir, ignore_errors=True)
                elif not res.ok:
                    say(f"  kept {run_dir}; replay: {res.replay}")
    except KeyboardInterrupt:
        interrupted = True
    write_summary(out, meta, results)
    say(markdown_table(results))
    say(f"summary: {out / 'chaos.md'} and chaos.json")
    if interrupted:
        say(f"interrupted: {max(len(results) - 1, 0)} trials finished")
        return 130
    return 0 if results and all(r.ok for r in results) else 1


def write_summary(out: Path, meta: dict, results: list[Result]) -> None:
    doc = {**meta, "baseline": {**(meta["baseline"] or {}), **(results[0].to_json() if results else {})},
           "trials": [r.to_json() for r in results[1:]]}
    (out / "chaos.json").write_text(json.dumps(doc, indent=1) + "\n")
    head = (f"# Chaos trials of {meta['name']}\n\nseed {meta['seed']}, signals {','.join(meta['signals'])}, "
            f"roles {meta['roles'] or 'all'}, bound {meta['bound_s']} s per trial; run directories under "
            f"`{out / 'runs'}` (passing trials' removed unless --keep).\n\n")
    (out / "chaos.md").write_text(head + markdown_table(results) + "\n")
