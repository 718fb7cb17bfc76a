"""No wait for a child is unbounded: a child that cannot die (frozen by the cgroup freezer,
state ``D`` under cgroup v1) is named by PID and state in one line and left behind, and the
stop returns within its bound; after the thaw it is gone. The freezer itself, both versions.

The bound is proved by what the stop asked for, not by a stopwatch: every signal it sent and
every wait it made, with the timeout it gave, are recorded (``Recorded``), and a wait that
ran out is marked so; a stop returns within the sum of the timeouts of its waits that ran out
plus the time the other children took to go."""

import signal
import subprocess
import sys

import pytest

from fedgrid.testbed.runs.orchestrator import STOP_GRACE_S, Group, PopenLauncher
from fedgrid.testbed.shells import freezer
from fedgrid.testbed.shells.procutil import KILL_WAIT_S, proc_state, stop
from tests.support import freezer_or_skip, pid_alive, wait_for

SLEEPER = [sys.executable, "-c", "import time; time.sleep(120)"]
TIMED_OUT = "timed out"


class Recorded:
    """A child's handle (a ``subprocess.Popen``) that appends to ``calls`` every signal sent to
    it, ``(name, "signal", sig)``, and every wait, ``(name, "wait", timeout, code or TIMED_OUT)``."""

    def __init__(self, proc: subprocess.Popen, name: str, calls: list):
        self.proc, self.name, self.calls = proc, name, calls
        self.pid = proc.pid

    @property
    def returncode(self):
        return self.proc.returncode

    def poll(self):
        return self.proc.poll()

    def send_signal(self, sig):
        self.calls.append((self.name, "signal", sig))
        self.proc.send_signal(sig)

    def wait(self, timeout=None):
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.calls.append((self.name, "wait", timeout, TIMED_OUT))
            raise
        self.calls.append((self.name, "wait", timeout, code))
        return code


class RecordingLauncher(PopenLauncher):
    def __init__(self, calls: list):
        self.calls = calls

    def start(self, name, argv, log_path, env, pass_fds):
        return Recorded(super().start(name, argv, log_path, env, pass_fds), name, self.calls)


def of(calls: list, name: str) -> list[tuple]:
    return [c[1:] for c in calls if c[0] == name]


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
    calls: list = []
    proc = Recorded(subprocess.Popen(SLEEPER), "sleeper", calls)
    handle = freezer.freeze(proc.pid, freezer.V1)
    try:
        assert stop(proc, grace=0.5, wait=1.0) is None
    finally:
        handle.thaw()
    # SIGTERM, its grace, SIGKILL, its wait: each wait with the timeout asked for, and no other
    # wait (so the stop returned within 0.5 + 1.0 s, however slow the machine)
    assert of(calls, "sleeper") == [("signal", signal.SIGTERM), ("wait", 0.5, TIMED_OUT),
                                    ("signal", signal.SIGKILL), ("wait", 1.0, TIMED_OUT)], calls
    assert proc.proc.wait(timeout=10) == -9  # the pending SIGKILL


def test_a_group_stop_names_the_unkillable_child_and_returns(tmp_path):
    freezer_or_skip(freezer.V1)
    calls: list = []
    group = Group(tmp_path / "logs", RecordingLauncher(calls))
    stuck = group.start("agent/G5", SLEEPER)
    group.start("center", SLEEPER)
    group.start("router", SLEEPER)
    wait_for(lambda: all(proc_state(p.pid) == "S" for p in group.procs.values()), 30, "the sleepers to be asleep")
    handle = freezer.freeze(stuck.pid, freezer.V1)
    try:
        left = group.stop_all()
        again = len(calls)
        assert group.stop_all() == []  # reported once,
        assert calls[again:] == [("agent/G5", "signal", signal.SIGCONT)]  # never signalled to stop or waited for again
    finally:
        handle.thaw()
    # the frozen child (it cannot act on SIGTERM): SIGKILL at once, no grace; one wait, KILL_WAIT_S at most, that ran out
    cont, kill = ("signal", signal.SIGCONT), ("signal", signal.SIGKILL)
    stuck_calls = of(calls[:again], "agent/G5")
    assert stuck_calls[:2] == [cont, kill] and ("signal", signal.SIGTERM) not in stuck_calls, stuck_calls
    waits = [c for c in stuck_calls if c[0] == "wait"]
    assert len(waits) == 1 and waits[0][1] <= KILL_WAIT_S and waits[0][2] == TIMED_OUT, stuck_calls
    # the others: SIGTERM and a wait within the grace that did not run out (they left on SIGTERM), the router last;
    # so the stop took KILL_WAIT_S plus the time the healthy ones took to go, not their grace on top
    for name in ("center", "router"):
        mine = of(calls, name)
        assert mine[:2] == [cont, ("signal", signal.SIGTERM)] and mine[2][0] == "wait", mine
        assert mine[2][1] <= STOP_GRACE_S and mine[2][2] == -signal.SIGTERM and len(mine) == 3, mine
    order = [(c[0], c[1]) for c in calls[:again] if c[1] != "signal" or c[2] != signal.SIGCONT]
    assert order.index(("router", "signal")) > order.index(("agent/G5", "wait")), calls  # the router after the roles
    assert [name for name, _ in left] == ["agent/G5"]
    line = left[0][1]
    assert f"agent/G5 (pid {stuck.pid}, state D" in line and "did not die" in line and "\n" not in line
    wait_for(lambda: not any(pid_alive(p.pid) for p in group.procs.values()), 10, "the group to be gone after the thaw")
