"""Supervision rules of ``testbed up`` on real child processes (no Zenoh needed)."""

import signal
import sys

import pytest

from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.runs import supervisor
from fedgrid.testbed.runs.observer import RunObserver
from fedgrid.testbed.runs.orchestrator import Group, PhaseFailed, Run, _supervise
from fedgrid.testbed.runs.supervisor import log_name
from fedgrid.testbed.shells.procutil import reap, signal_process
from tests.support import pid_alive, wait_for

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]
HANG_S = 60.0  # s a stand-in plant waits for its cue before it gives up (exit 1: the test fails, it does not hang)


def plant_until(marker) -> list[str]:
    """A stand-in plant that finishes (exit 0) once ``marker`` exists: no sleep to outlast a rule."""
    return [sys.executable, "-c", f"import os, sys, time\nend = time.monotonic() + {HANG_S}\n"
            f"while not os.path.exists({str(marker)!r}):\n    if time.monotonic() > end: sys.exit(1)\n"
            "    time.sleep(0.05)"]


def cue_plant_when(run, marker, done) -> None:
    """Touch ``marker`` (the stand-in plant's cue) once ``done(kinds, events)`` holds for the
    events the run has recorded: the phase ends only after what the test waits for happened."""
    record = run.event

    def event(ev, record_it=True):
        record(ev, record_it)
        if done([e["kind"] for e in run.events], run.events):
            marker.touch()

    run.event = event


def run_of(tmp_path):
    sc = parse_scenario({"name": "x"})
    return Run(sc, tmp_path, "run", endpoint="tcp/127.0.0.1:1", clock=None, progress=RunObserver(),
               router=Group(tmp_path / "logs"))


def test_a_child_that_crashes_on_its_own_stops_the_group(tmp_path):
    group = Group(tmp_path / "logs")
    group.start("plant", SLEEPER)
    group.start("agent/G4", [sys.executable, "-c", "import sys; sys.exit(3)"])
    with pytest.raises(PhaseFailed, match="agent/G4 crashed with exit code 3") as failed:
        _supervise(run_of(tmp_path), group, "execute", "plant")
    assert failed.value.code == 1
    pids = [p.pid for p in group.procs.values()]
    group.stop_all()
    assert not any(pid_alive(pid) for pid in pids)


def sleeper_run(tmp_path, seconds: float = 60):
    """A run whose restarts start a sleeper instead of a node."""
    run = run_of(tmp_path)
    run.argv = lambda name, phase, resume=False: [sys.executable, "-c", f"import time; time.sleep({seconds})"]
    return run


def test_a_killed_agent_is_restarted_and_the_phase_goes_on(tmp_path):
    group = Group(tmp_path / "logs")
    group.start("plant", plant_until(tmp_path / "cue"))
    victim = group.start("agent/G4", SLEEPER)
    victim.send_signal(signal.SIGKILL)
    run = sleeper_run(tmp_path)
    cue_plant_when(run, tmp_path / "cue", lambda kinds, _: "process_restarted" in kinds)
    _supervise(run, group, "execute", "plant")  # returns: the plant finished, a success
    events = run.events
    assert [e["kind"] for e in events] == ["process_exit", "process_restarted"]
    assert events[0]["process"] == "agent/G4" and events[0]["returncode"] == -signal.SIGKILL
    assert group.procs["agent/G4"].pid != victim.pid and group.procs["agent/G4"].poll() is None
    group.stop_all()


def test_a_node_stopped_by_sigterm_counts_as_killed_not_as_a_crash(tmp_path):
    group = Group(tmp_path / "logs")
    group.start("plant", plant_until(tmp_path / "cue"))
    group.start("center", [sys.executable, "-c", "import sys; sys.exit(143)"])  # 128 + SIGTERM, as a node leaves
    run = sleeper_run(tmp_path)
    cue_plant_when(run, tmp_path / "cue", lambda kinds, _: "process_restarted" in kinds)
    _supervise(run, group, "execute", "plant")
    assert [e["kind"] for e in run.events] == ["process_exit", "process_restarted"]
    assert "stopped by SIGTERM" in run.events[0]["what"]
    group.stop_all()


def test_restarts_are_bounded_then_the_run_goes_on_without_the_process(tmp_path):
    from fedgrid.testbed.runs.supervision import MAX_RESTARTS

    group = Group(tmp_path / "logs")
    group.start("plant", plant_until(tmp_path / "cue"))
    group.start("agent/G7", [sys.executable, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGKILL)"])
    run = run_of(tmp_path)
    run.argv = lambda name, phase, resume=False: [sys.executable, "-c",
                                                  "import os, signal, time; time.sleep(0.2); os.kill(os.getpid(), signal.SIGKILL)"]
    cue_plant_when(run, tmp_path / "cue", lambda _, events: "the run goes on without it" in events[-1]["what"])
    _supervise(run, group, "execute", "plant")
    kinds = [e["kind"] for e in run.events]
    assert kinds.count("process_restarted") == MAX_RESTARTS
    assert "the run goes on without it" in run.events[-1]["what"]
    group.stop_all()


def test_a_paused_agent_is_killed_as_hung_and_restarted(tmp_path):
    group = Group(tmp_path / "logs")
    group.start("plant", plant_until(tmp_path / "cue"))
    victim = group.start("agent/G3", SLEEPER)
    victim.send_signal(signal.SIGSTOP)
    run = sleeper_run(tmp_path)
    cue_plant_when(run, tmp_path / "cue", lambda kinds, _: "process_restarted" in kinds)
    _supervise(run, group, "execute", "plant")
    hung = [e for e in run.events if e["kind"] == "process_hung"]
    assert len(hung) == 1 and hung[0]["process"] == "agent/G3" and "stopped (state T" in hung[0]["what"]
    assert victim.returncode == -signal.SIGKILL and not pid_alive(victim.pid)
    assert run.events[-1]["kind"] == "process_restarted"
    group.stop_all()


@pytest.mark.parametrize("victim", ["plant", "router"])
def test_a_paused_plant_or_router_fails_the_run_naming_it(tmp_path, victim):
    group = Group(tmp_path / "logs")
    group.start("plant", SLEEPER)
    group.start("agent/G2", SLEEPER)
    run = run_of(tmp_path)
    run.router.start("router", SLEEPER)
    target = group.procs["plant"] if victim == "plant" else run.router.procs["router"]
    target.send_signal(signal.SIGSTOP)
    with pytest.raises(PhaseFailed) as failed:
        _supervise(run, group, "execute", "plant")
    name = "the plant" if victim == "plant" else "the Zenoh router"
    assert failed.value.reason.startswith(name) and "stopped (state T" in failed.value.reason
    # failed by the pause, first: the paused plant killed as hung (the router left to stop_all), and nothing else
    # ended or restarted before
    assert target.poll() == (-signal.SIGKILL if victim == "plant" else None) and group.procs["agent/G2"].poll() is None
    assert [(e["kind"], e["process"]) for e in run.events] == [("process_hung", victim)]
    group.stop_all()
    run.router.stop_all()
    assert not any(pid_alive(p.pid) for p in [*group.procs.values(), *run.router.procs.values()])


def test_an_agent_killed_in_collection_restarts_the_phase(tmp_path):
    from fedgrid.testbed.runs.orchestrator import RestartPhase

    group = Group(tmp_path / "logs")
    group.start("plant", SLEEPER)
    group.start("agent/G5", [sys.executable, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGKILL)"])
    run = run_of(tmp_path)
    with pytest.raises(RestartPhase, match="agent/G5 was killed by SIGKILL"):
        _supervise(run, group, "collect", "plant")
    assert run.disturbed == ["agent/G5 was killed by SIGKILL"]
    group.stop_all()


def test_stop_all_escalates_to_sigkill(tmp_path, monkeypatch):
    """A child that ignores SIGTERM gets SIGKILL once its grace is over, not its own end."""
    group = Group(tmp_path / "logs")
    stubborn = group.start("center", [sys.executable, "-c",
                                      "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                                      "print('ready', flush=True); time.sleep(60)"])
    wait_for(lambda: "ready" in (tmp_path / "logs" / log_name("center")).read_text(), 60, "the SIGTERM handler")
    sent, waits = [], []
    monkeypatch.setattr(supervisor, "signal_process", lambda proc, sig: sent.append(sig) or signal_process(proc, sig))
    monkeypatch.setattr(supervisor, "reap", lambda proc, timeout: waits.append(timeout) or reap(proc, timeout))
    assert group.stop_all(grace=0.5) == []
    assert sent == [signal.SIGCONT, signal.SIGTERM, signal.SIGKILL] and stubborn.returncode == -signal.SIGKILL
    assert len(waits) == 2 and waits[0] <= 0.5  # SIGKILL after the grace asked for, then reaped
    assert not pid_alive(stubborn.pid)


def test_a_checked_up_result_stops_a_caller_on_ctrl_c_and_fails_on_a_failure(tmp_path):
    from fedgrid.testbed.runs.orchestrator import UpResult

    done = UpResult(0, tmp_path)
    assert done.checked() is done
    with pytest.raises(KeyboardInterrupt):
        UpResult(130, tmp_path, "interrupted (SIGINT)").checked()
    with pytest.raises(RuntimeError, match="the plant died"):
        UpResult(1, tmp_path, "the plant died").checked()
