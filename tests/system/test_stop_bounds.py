"""No wait for a child is unbounded: a child that cannot die (frozen by the cgroup freezer,
state ``D`` under cgroup v1) is named by PID and state in one line and left behind, and the
stop returns within its bound; after the thaw it is gone. The freezer itself, both versions."""

import subprocess
import sys
import time

import pytest

from fedgrid.testbed.runs.orchestrator import STOP_GRACE_S, Group
from fedgrid.testbed.shells import freezer
from fedgrid.testbed.shells.procutil import KILL_WAIT_S, proc_state, stop
from tests.support import freezer_or_skip, pid_alive, wait_for

SLEEPER = [sys.executable, "-c", "import time; time.sleep(120)"]


@pytest.mark.parametrize("version", [freezer.V1, freezer.V2])
def test_the_freezer_freezes_and_thaws_a_process(version):
    freezer_or_skip(version)
    proc = subprocess.Popen(SLEEPER)
    try:
        wait_for(lambda: proc_state(proc.pid) == "S", 30, "the sleeper to be asleep")  # past its start-up
        with freezer.freeze(proc.pid, version) as handle:
            assert freezer.frozen(proc.pid)
            want = "D" if version == freezer.V1 else "S"
            wait_for(lambda: proc_state(proc.pid) == want, 5, f"state {want}")
        assert handle.thawed and not freezer.frozen(proc.pid) and not handle.cgroup.exists()
        assert proc.poll() is None  # thawed, not harmed
    finally:
        proc.kill()
        proc.wait(timeout=10)


def test_stop_gives_up_on_a_child_that_cannot_die_and_it_is_gone_after_the_thaw():
    freezer_or_skip(freezer.V1)
    proc = subprocess.Popen(SLEEPER)
    handle = freezer.freeze(proc.pid, freezer.V1)
    try:
        t0 = time.monotonic()
        assert stop(proc, grace=0.5, wait=1.0) is None
        assert time.monotonic() - t0 < 0.5 + 1.0 + 1.0
    finally:
        handle.thaw()
    assert proc.wait(timeout=10) == -9  # the pending SIGKILL


def test_a_group_stop_names_the_unkillable_child_and_returns(tmp_path):
    freezer_or_skip(freezer.V1)
    group = Group(tmp_path / "logs")
    stuck = group.start("agent/G5", SLEEPER)
    group.start("center", SLEEPER)
    group.start("router", SLEEPER)
    handle = freezer.freeze(stuck.pid, freezer.V1)
    try:
        t0 = time.monotonic()
        left = group.stop_all()
        took = time.monotonic() - t0
    finally:
        handle.thaw()
    assert took < STOP_GRACE_S + KILL_WAIT_S + 1.0, took
    assert [name for name, _ in left] == ["agent/G5"]
    line = left[0][1]
    assert f"agent/G5 (pid {stuck.pid}, state D" in line and "did not die" in line and "\n" not in line
    assert group.stop_all() == []  # reported once, never waited for again
    wait_for(lambda: not any(pid_alive(p.pid) for p in group.procs.values()), 10, "the group to be gone after the thaw")
