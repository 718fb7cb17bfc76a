"""Every kind of hang, under ``testbed up``, one test per cell: the plant, the router, the
center, an agent and the aggregator, each frozen by the cgroup freezer (cgroup v1: state
``D``, SIGKILL pending until the thaw) in the phase where it matters and each made to
deadlock (SIGUSR1: state ``S``) or spin (SIGUSR2: ``R``). The run ends or goes on as the
supervision policy says, by the documented rule (its bound checked against the time the
watchdog measured itself, not a stopwatch of the test's: that the rule fires at its first
look past the bound is tests/unit/test_watchdog.py's and test_supervisor.py's, on a fake
clock), naming the right process and no other; ``testbed up`` returns although a frozen process cannot die; after the thaw nothing
of the group is left.

Real processes over real Zenoh. The restart cells share a run: two victims at once in a
realtime run (so that the run is still going when they are back), with two CPU hogs beside
it (a loaded machine must not make a healthy process look hung); the fatal cells end their
run, one each; the aggregator's cells share one short training."""

import json
import os
import re
import subprocess

import pytest

from fedgrid.testbed.runs.supervision import ROUTER_LOST_S, SILENT_S, STOPPED_S
from fedgrid.testbed.shells.freezer import freeze
from fedgrid.testbed.shells.procutil import DEADLOCK_SIGNAL, KILL_WAIT_S, SPIN_SIGNAL, kill
from fedgrid.testbed.tools.chaos import port_free
from tests.support import (
    cli_exe,
    cpu_hogs,
    few_clients,
    freezer_or_skip,
    pid_alive,
    port_of,
    processes,
    wait_for,
    write_scenario,
)

# The watchdog's rules as its reasons say them, each with its bound and the time it measured ("for 3.2 s")
RULES = {"frozen": (r"frozen by a cgroup freezer \(state \w, e\.g\. docker pause\) for (\d+\.\d) s", STOPPED_S),
         "silent": (r"silent: no heartbeat for (\d+\.\d) s \(bound", SILENT_S),
         "unreachable": (r"unreachable: the orchestrator's session has had no router for (\d+\.\d) s", ROUTER_LOST_S),
         "routing nothing": (r"routing nothing: no process of the group has been heard for (\d+\.\d) s", SILENT_S)}


def rules_fired(what: str) -> dict[str, float]:
    """The watchdog rules named in ``what``, with the time each measured; each at least its bound
    (a floor on the watchdog's own clock: it fails only if a rule fires early, never on a slow machine)."""
    fired = {rule: float(m[1]) for rule, (pattern, _) in RULES.items() if (m := re.search(pattern, what))}
    for rule, measured in fired.items():
        assert measured >= RULES[rule][1], (rule, what)
    return fired


def kinds_of(events: list[dict], process: str) -> list[str]:
    return [e["kind"] for e in events if e.get("process") == process or e.get("peer") == process]


class Hit:
    """One ``testbed up`` and the processes it struck; ``result()`` waits for it to return."""

    def __init__(self, tmp, raw: dict, name: str = "run"):
        self.out = tmp / name
        f = write_scenario(tmp / f"{name}.yaml", raw)
        self.proc = subprocess.Popen([cli_exe(), "up", str(f), "--out", str(self.out)], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.frozen, self.pids, self.struck = [], {}, {}
        self.stdout = ""

    def log(self, role: str, phase: str = "execute") -> str:
        f = self.out / "logs" / ("" if phase == "execute" else phase) / (role.replace("/", "_") + ".log")
        return f.read_text(errors="replace") if f.exists() else ""

    def when(self, predicate, what: str, timeout: float = 180) -> None:
        wait_for(lambda: predicate() or self.proc.poll() is not None, timeout, what)
        assert self.proc.poll() is None, f"testbed up ended before {what}: {self.proc.stderr.read()[-2000:]}"

    def strike(self, victim: str, how: str) -> int:
        """Freeze, deadlock or spin ``victim``'s current process; its pid."""
        info = processes(self.out)
        self.pids.update(info["pids"])
        pid = info["pids"][victim]
        if how == "freeze":
            self.frozen.append(freeze(pid))
        else:
            os.kill(pid, DEADLOCK_SIGNAL if how == "deadlock" else SPIN_SIGNAL)
        self.struck[victim] = pid
        return pid

    def result(self, timeout: float):
        """(return code, stderr) of ``testbed up``; ``timeout`` only bounds a hang."""
        try:
            self.stdout, err = self.proc.communicate(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                kill(self.proc)
            for f in self.frozen:
                f.thaw()
        try:
            self.pids.update(processes(self.out)["pids"])
        except (OSError, ValueError):
            pass
        return self.proc.returncode, err

    def outcome(self) -> dict:
        return json.loads((self.out / "outcome.json").read_text())

    def assert_nothing_left(self):
        pids = set(self.pids.values()) | set(self.struck.values())
        wait_for(lambda: not any(pid_alive(p) for p in pids), 15, "the group to be gone after the thaw")
        info = processes(self.out)
        assert wait_for(lambda: port_free(port_of(info["endpoint"])), 15, "the router's port to be free")


def stepping(hit: Hit) -> bool:
    return "started stepping" in hit.log("plant")


def cpfl(horizon: float, **extra) -> dict:
    return {"name": "cpfl", "plant": {"horizon": horizon}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"},
            **extra}


# --- the restart cells: center and an agent, in execution -------------------------------------

PAIRS = {"a": (("center", "freeze"), ("agent/G5", "deadlock")),
         "b": (("center", "deadlock"), ("agent/G6", "freeze"))}


@pytest.fixture(scope="module")
def restarted(tmp_path_factory):
    """The run of a pair, made when a test first asks for it: both victims struck at once once
    the plant steps (realtime, 25 s), two CPU hogs beside it."""
    freezer_or_skip()
    runs = {}

    def run_of(key: str):
        if key not in runs:
            with cpu_hogs(2):
                hit = Hit(tmp_path_factory.mktemp(f"restart-{key}"), cpfl(25.0, runtime={"clock": "realtime"}))
                try:
                    hit.when(lambda: stepping(hit), "the plant to step")
                    for victim, how in PAIRS[key]:
                        hit.strike(victim, how)
                finally:
                    runs[key] = (hit, *hit.result(120))
        return runs[key]

    return run_of


def hung_events(out) -> list[dict]:
    return [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()
            if json.loads(ln)["kind"] == "process_hung"]


CELLS = [(key, victim, how) for key, pair in PAIRS.items() for victim, how in pair]


@pytest.mark.parametrize("key,victim,how", CELLS, ids=[f"{v}-{h}" for _, v, h in CELLS])
def test_a_hung_center_or_agent_is_restarted_and_the_run_goes_on(restarted, key, victim, how):
    hit, code, err = restarted(key)
    assert code == 0, err[-2000:]
    hung = {e["process"]: e for e in hung_events(hit.out)}
    assert set(hung) == {v for v, _ in PAIRS[key]}, hung  # the victims, and no healthy process on a loaded machine
    ev = hung[victim]
    pid = hit.struck[victim]
    # the fast rule for a freeze, the heartbeat's for a deadlock, after at least its bound on the watchdog's clock
    assert set(rules_fired(ev["what"])) == {"frozen" if how == "freeze" else "silent"}, ev["what"]
    events = [json.loads(ln) for ln in (hit.out / "events.jsonl").read_text().splitlines()]
    mine = kinds_of(events, victim)
    outcome = hit.outcome()
    left = [u for u in outcome["unkillable"] if u["process"] == victim]
    if how == "freeze":  # cgroup v1: the SIGKILL waits for the thaw; named, recorded, left behind, then replaced
        assert left and left[0]["pid"] == pid and left[0]["state"] == "D", outcome["unkillable"]
        assert any(e["kind"] == "process_unkillable" and e["pid"] == pid for e in events)
        assert f"{victim} (pid {pid}, state D" in hit.stdout, hit.stdout[-2000:]  # the one line, as the user sees it
        assert f"did not die within {KILL_WAIT_S:.0f} s" in ev["what"], ev["what"]  # waited for once, its bound
        struck_to_restart = ["process_unkillable", "process_hung", "process_restarted"]
    else:
        assert not left
        struck_to_restart = ["process_hung", "process_restarted"]
    # in that order: named hung (killed) before a new process was started, then (an agent) heard back by the plant
    assert [k for k in mine if k in struck_to_restart] == struck_to_restart, mine
    assert hit.pids[victim] != pid  # the process running at the end is the replacement
    if victim.startswith("agent/"):
        assert "peer_back" in mine[mine.index("process_restarted"):], f"the agent never came back: {mine}"
    hit.assert_nothing_left()


# --- the fatal cells: the plant and the router ------------------------------------------------

FATAL = [(v, h) for v in ("plant", "router") for h in ("freeze", "deadlock")]


@pytest.mark.parametrize("victim,how", FATAL, ids=[f"{v}-{h}" for v, h in FATAL])
def test_a_hung_plant_or_router_ends_the_run_naming_it(tmp_path, victim, how):
    if how == "freeze":
        freezer_or_skip()
    hit = Hit(tmp_path, cpfl(30.0))
    try:
        hit.when(lambda: stepping(hit), "the plant to step")
        pid = hit.strike(victim, how)
    finally:
        code, err = hit.result(120)
    assert code == 1, err[-2000:]
    reason = err.strip().splitlines()[-1]
    assert reason.startswith("testbed up failed: ") and "Traceback" not in err, err[-2000:]
    assert ("router" if victim == "router" else "the plant") in reason, reason
    # ended by a watchdog rule (at least its bound, on its own clock), the one meant for the blow: never a timeout
    # of a role's own (the plant's start or step deadlines) nor the test's
    fired = rules_fired(reason)
    if victim == "plant":
        assert set(fired) == {"frozen" if how == "freeze" else "silent"}, reason
    elif not fired:  # the plant stepped alone to its end first: its phase fails for the router it had lost
        assert re.fullmatch(r"testbed up failed: the Zenoh router (was unreachable \(the orchestrator's session had no "
                            r"router\)|was frozen by a cgroup freezer) when the plant finished the execute phase",
                            reason), reason
    else:  # the router's own freezer state, or its sessions lost or silent, whichever the watchdog saw first
        assert len(fired) == 1 and set(fired) <= ({"frozen", "unreachable"} if how == "freeze" else
                                                  {"unreachable", "routing nothing"}), reason
    outcome = hit.outcome()
    assert outcome["code"] == 1 and outcome["reason"] == reason[len("testbed up failed: "):]
    if how == "freeze":
        assert [u["pid"] for u in outcome["unkillable"]] == [pid], outcome["unkillable"]
    hung = [h["process"] for h in outcome["hung"]]
    assert set(hung) <= {victim}, hung  # nobody else blamed (the router may end the run before it is called hung)
    hit.assert_nothing_left()


# --- the aggregator, in training --------------------------------------------------------------

@pytest.fixture(scope="module")
def aggregator_run(tmp_path_factory):
    """The aggregator frozen once round 1 is in, then its restarted process deadlocked."""
    freezer_or_skip()
    hit = Hit(tmp_path_factory.mktemp("aggregator"), few_clients("short", rounds=4))
    rounds = hit.out / "fl_rounds.jsonl"
    try:
        hit.when(lambda: rounds.exists() and processes(hit.out)["phase"] == "train", "round 1 to be in", 300)
        first = hit.strike("aggregator", "freeze")
        hit.when(lambda: processes(hit.out)["pids"]["aggregator"] != first
                 and hit.log("aggregator", "train").count(" up: connected") >= 2, "the aggregator to be restarted")
        hit.strike("aggregator", "deadlock")  # the restarted one, before it can finish the rounds
        hit.when(lambda: hit.log("aggregator", "train").count(" up: connected") >= 3, "the second restart")
    finally:
        result = hit.result(180)
    return hit, *result


@pytest.mark.parametrize("how", ["freeze", "deadlock"])
def test_a_hung_aggregator_is_restarted_and_resumes_the_rounds(aggregator_run, how):
    hit, code, err = aggregator_run
    assert code == 0, err[-2000:]
    hung = hit.outcome()["hung"]
    assert [h["process"] for h in hung] == ["aggregator", "aggregator"], hung  # nobody else
    ev = hung[0 if how == "freeze" else 1]
    assert ev["phase"] == "train"
    assert set(rules_fired(ev["what"])) == {"frozen" if how == "freeze" else "silent"}, ev["what"]
    rounds = [json.loads(ln)["round"] for ln in (hit.out / "fl_rounds.jsonl").read_text().splitlines()]
    assert rounds == [1, 2, 3, 4]  # resumed from the checkpoint each time: no round lost or repeated
    assert "--resume" in json.dumps(json.loads((hit.out / "metrics.json").read_text())["communication"]["outages"])
    if how == "freeze":
        assert [u["process"] for u in hit.outcome()["unkillable"]] == ["aggregator"]
    hit.assert_nothing_left()


def test_the_center_and_an_agent_frozen_while_the_group_starts_are_replaced_and_the_run_goes_on(tmp_path):
    """Frozen as soon as their PIDs are known, mostly before they say ready (forked, they may
    already have): the plant would give up after ``runtime.start_timeout_s``; the fast path
    replaces both well before that. Realtime, so that a run stepping already outlasts the
    detection bound even on a loaded machine."""
    freezer_or_skip()
    hit = Hit(tmp_path, cpfl(10.0, runtime={"clock": "realtime"}))
    try:
        hit.when(lambda: (hit.out / "processes.json").exists(), "the group to start")
        for victim in ("center", "agent/G5"):
            hit.strike(victim, "freeze")
    finally:
        code, err = hit.result(180)
    assert code == 0, err[-2000:]
    outcome = hit.outcome()
    assert sorted(h["process"] for h in outcome["hung"]) == ["agent/G5", "center"], outcome["hung"]
    assert sorted(u["process"] for u in outcome["unkillable"]) == ["agent/G5", "center"]
    hit.assert_nothing_left()
