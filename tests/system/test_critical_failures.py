"""The two processes every run depends on, the router and the plant, killed or paused in each
phase under ``testbed up``: the run ends with exit 1, the one-line reason names the process
and the mechanism that ended it (its exit, seen at once; or the watchdog's state-T rule, after
the time it recorded, at least ``STOPPED_S``: never a timeout of a role's own, such as the
plant's start timeout or a round's), no process of the group is left and the router's port is
free. How long the stop after it may take is bounded by the stop's own waits
(tests/system/test_stop_bounds.py). Then the orchestrator itself killed while the router is
paused: nothing outlives it.

Real processes over real Zenoh: the collect and train cells on a short training with lockstep
collection, the execute cells on F2 under CPFL (the same supervision, without torch's start-up)."""

import json
import os
import re
import signal
import subprocess

import pytest

from fedgrid.testbed.runs.supervision import ROUTER_LOST_S, STOPPED_S
from fedgrid.testbed.shells.procutil import kill, proc_state
from fedgrid.testbed.tools.chaos import port_free
from tests.support import cli_exe, few_clients, pid_alive, port_of, processes, wait_for, write_scenario

HANG_S = 120.0  # wall s from the signal to the end of testbed up: only bounds a hang of the test
STOPPED = "is stopped (state T, e.g. SIGSTOP: a hung host) for "


def scenario_for(tmp, phase):
    if phase == "execute":
        return write_scenario(tmp / "cpfl.yaml", {"name": "cpfl", "plant": {"horizon": 20.0}, "grid": {"fault": "F2"}})
    return write_scenario(tmp / "short.yaml", few_clients("short"))


def phase_started(out, phase):
    try:
        info = processes(out)
    except (OSError, ValueError):
        return None
    return info if info["phase"] == phase else None


def ready_to_hit(out, phase):
    """The moment to strike: the plant stepping (collect, execute) or a round done (train)."""
    info = phase_started(out, phase)
    if info is None:
        return None
    if phase == "train":
        return info if (out / "fl_rounds.jsonl").exists() else None
    log = out / "logs" / ("collect/plant.log" if phase == "collect" else "plant.log")
    return info if log.exists() and "started stepping" in log.read_text() else None


CELLS = [(victim, phase, sig) for victim, phases in (("router", ("collect", "train", "execute")),
                                                      ("plant", ("collect", "execute")))
         for phase in phases for sig in ("kill", "stop")]


@pytest.mark.parametrize("victim,phase,sig", CELLS, ids=[f"{v}-{p}-{s}" for v, p, s in CELLS])
def test_the_router_or_the_plant_failing_ends_the_run_naming_it(tmp_path, victim, phase, sig):
    out = tmp_path / "run"
    argv = [cli_exe(), "up", str(scenario_for(tmp_path, phase)), "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        info = wait_for(lambda: ready_to_hit(out, phase), 300, f"the {phase} phase to be under way")
        os.kill(info["pids"][victim], signal.SIGKILL if sig == "kill" else signal.SIGSTOP)
        _, stderr = proc.communicate(timeout=HANG_S)
    finally:
        if proc.poll() is None:
            kill(proc)
    assert proc.returncode == 1, stderr[-2000:]
    reason = stderr.strip().splitlines()[-1]
    assert reason.startswith("testbed up failed: ") and "Traceback" not in stderr, stderr[-2000:]
    assert ("router" if victim == "router" else "the plant") in reason, reason
    assert_ended_by(reason[len("testbed up failed: "):], processes_outcome(out), victim, phase, sig)
    final = processes(out)
    pids = {**info["pids"], **final["pids"]}
    wait_for(lambda: not any(pid_alive(p) for p in pids.values()), 10, "every process of the group to be gone")
    assert wait_for(lambda: port_free(port_of(final["endpoint"])), 10, "the router's port to be free")


def processes_outcome(out) -> dict:
    return json.loads((out / "outcome.json").read_text())


def assert_ended_by(reason: str, outcome: dict, victim: str, phase: str, sig: str) -> None:
    """The run ended by the mechanism meant for the blow, as the orchestrator recorded it."""
    assert outcome["code"] == 1 and outcome["reason"] == reason, outcome
    hung = [h["process"] for h in outcome["hung"]]
    if sig == "kill":  # the exit, seen by the supervision's poll: no rule's bound, nobody called hung
        assert reason == ("the Zenoh router exited (killed by SIGKILL; see logs/router.log)" if victim == "router"
                          else f"the plant was killed by SIGKILL in the {phase} phase"), reason
        assert hung == [], outcome["hung"]
        return
    # SIGSTOP: the watchdog's state-T rule (for the router, or its lost session: ROUTER_LOST_S), after the time it
    # measured itself, which is at least the rule's bound (a floor: it fails only if the rule fires early)
    assert hung == [victim], outcome["hung"]
    if victim == "router":
        m = re.fullmatch(r"the Zenoh router is (stopped \(state T, e\.g\. SIGSTOP: a hung host\)|unreachable: the "
                         r"orchestrator's session has had no router) for (\d+\.\d) s", reason)
        assert m, reason
        assert float(m[2]) >= (STOPPED_S if m[1].startswith("stopped") else ROUTER_LOST_S), reason
    else:
        m = re.fullmatch(rf"the plant {re.escape(STOPPED)}(\d+\.\d) s; killed \(SIGKILL\) in the {phase} phase", reason)
        assert m and float(m[1]) >= STOPPED_S, reason
    what = reason.removeprefix("the Zenoh " if victim == "router" else "the ").removesuffix(f" in the {phase} phase")
    assert outcome["hung"][0]["what"] == what, (outcome["hung"], reason)  # the event the reason came from


def test_a_paused_router_does_not_outlive_a_killed_orchestrator(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([cli_exe(), "up", str(scenario_for(tmp_path, "execute")), "--out", str(out)],
                            stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        info = wait_for(lambda: ready_to_hit(out, "execute"), 300, "the execution to be under way")
        os.kill(info["pids"]["router"], signal.SIGSTOP)
        wait_for(lambda: proc_state(info["pids"]["router"]) == "T", 10, "the router to be paused")
        kill(proc)  # SIGKILL: no chance to stop anything itself
        wait_for(lambda: not any(pid_alive(p) for p in info["pids"].values()), 10,
                 "every child, the paused router included, to be gone")
        assert wait_for(lambda: port_free(port_of(info["endpoint"])), 10, "the router's port to be free")
    finally:
        if proc.poll() is None:
            kill(proc)
