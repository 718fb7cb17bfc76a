"""Supervision rules of ``testbed up`` on real child processes (no Zenoh needed)."""

import signal
import sys
import time

import pytest

from testbed.orchestrator import Group, PhaseFailed, Progress, Run, _supervise
from testbed.scenario import parse_scenario

from conftest import pid_alive

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]


def run_of(tmp_path):
    sc = parse_scenario({"name": "x"})
    return Run(sc, tmp_path, "run", "tcp/127.0.0.1:1", None, (), Progress(sc, stream=open("/dev/null", "w")),
               Group(tmp_path / "logs"))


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


def test_a_killed_agent_is_an_outage_and_the_plant_decides(tmp_path):
    group = Group(tmp_path / "logs")
    group.start("plant", [sys.executable, "-c", "import time; time.sleep(1.5)"])
    victim = group.start("agent/G4", SLEEPER)
    time.sleep(0.3)
    victim.send_signal(signal.SIGKILL)
    run = run_of(tmp_path)
    _supervise(run, group, "execute", "plant")  # returns: the plant finished, a success
    events = run.events
    assert [e["process"] for e in events if e["kind"] == "process_exit"] == ["agent/G4"]
    assert events[0]["returncode"] == -signal.SIGKILL
    group.stop_all()


def test_stop_all_escalates_to_sigkill(tmp_path):
    group = Group(tmp_path / "logs")
    stubborn = group.start("center", [sys.executable, "-c",
                                      "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                                      "print('ready', flush=True); time.sleep(60)"])
    time.sleep(0.5)
    t0 = time.monotonic()
    group.stop_all(grace=0.5)
    assert stubborn.returncode == -signal.SIGKILL
    assert time.monotonic() - t0 < 5
    assert not pid_alive(stubborn.pid)


def test_a_checked_up_result_stops_a_caller_on_ctrl_c_and_fails_on_a_failure(tmp_path):
    from testbed.orchestrator import UpResult

    done = UpResult(0, tmp_path)
    assert done.checked() is done
    with pytest.raises(KeyboardInterrupt):
        UpResult(130, tmp_path, "interrupted (SIGINT)").checked()
    with pytest.raises(RuntimeError, match="the plant died"):
        UpResult(1, tmp_path, "the plant died").checked()
