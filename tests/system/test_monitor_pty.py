"""`testbed monitor` in a real pseudo-terminal, attached to a running `testbed up` (one run for
the module: the observers watch it, then the last test kills it under a monitor)."""

import os
import pty
import re
import select
import signal
import subprocess
import time

import pytest

from fedgrid.testbed.tools.monitor import SILENT_S
from tests.support import (
    assert_group_gone,
    cli_exe,
    pid_alive,
    processes,
    start_up,
    stop_with_sigint,
    stopped_at_exit,
    wait_for,
    write_scenario,
)

ANSI = re.compile(r"\x1b\[[0-9;?]*[a-zA-Z]")


class Terminal:
    """A process on a real pseudo-terminal: what it drew, and keys typed into it."""

    def __init__(self, argv):
        self.master, slave = pty.openpty()
        self.proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, close_fds=True,
                                     env={**os.environ, "COLUMNS": "140", "LINES": "60", "TERM": "xterm-256color"})
        os.close(slave)
        self.raw = b""

    def read_until(self, predicate, timeout: float) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if select.select([self.master], [], [], 0.2)[0]:
                try:
                    self.raw += os.read(self.master, 65536)
                except OSError:
                    break
            if predicate(self.text):
                return self.text
            if self.proc.poll() is not None:
                break
        raise AssertionError(f"the terminal never showed what was expected; it showed:\n{self.text[-3000:]}")

    @property
    def text(self) -> str:
        return ANSI.sub("", self.raw.decode(errors="replace"))

    def wait(self, timeout: float) -> int:
        """The process's exit code, reading what it draws meanwhile (a terminal that nobody
        reads fills up and blocks the writer, as a real one never does)."""
        end = time.monotonic() + timeout
        while self.proc.poll() is None and time.monotonic() < end:
            if select.select([self.master], [], [], 0.1)[0]:
                try:
                    self.raw += os.read(self.master, 65536)
                except OSError:
                    break
        return self.proc.wait(timeout=max(0.0, end - time.monotonic()))

    def drain(self) -> None:
        """Read what is left after the process exited."""
        while select.select([self.master], [], [], 0.5)[0]:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            self.raw += data

    def line_discipline_restored(self) -> bool:
        """Canonical mode and echo on, as a shell needs them."""
        import termios

        lflag = termios.tcgetattr(self.master)[3]
        return bool(lflag & termios.ICANON) and bool(lflag & termios.ECHO)

    def type(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def close(self) -> None:
        stop_with_sigint(self.proc)
        os.close(self.master)


def all_generators_shown(text: str) -> bool:
    frame = text[text.rfind("fedgrid run"):]
    return all(re.search(rf"\n{g}\s+(CPFL|DPFL|NN|none|missing|offline)\s", frame) for g in
               ["G1", "G2", "G3", "G4", "G5", "G6", "G7", "G8", "G9", "G10"])


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    """A running ``testbed up`` (its process and its run directory's parent ``logs``), stopped
    at the end of the module if a test left it running."""
    # long enough that the run is still stepping, with G6's link down, when both observers
    # are done on a fast idle machine (60 s simulated took under 50 s of wall time here); the
    # last test kills it. The link goes down at 30 s simulated: the monitor sees only the
    # events after it attached, and with two CPU hogs beside the suite its start-up outlasted
    # 8 s simulated (~4 s of wall time at 2x real time)
    tmp_path = tmp_path_factory.mktemp("watched")
    raw = {"name": "watched", "plant": {"horizon": 300.0}, "grid": {"fault": "F2"},
           "network": [{"kind": "link_down", "link": "G6<->center", "window": [30.0, 280.0]}]}
    f = write_scenario(tmp_path / "watched.yaml", raw)
    logs = tmp_path / "logs"
    up = start_up(f, logs / "watched")
    with stopped_at_exit(up):
        wait_for(lambda: (logs / "watched" / "processes.json").exists(), 60, "the run to start")
        yield up, logs


def test_the_monitor_shows_phase_generators_and_a_link_down_and_leaves_cleanly(watched):
    up, logs = watched
    term = Terminal([cli_exe(), "monitor", "--logs", str(logs)])
    try:
        def g6_cut_off(t):  # the link-down event, and G6 on its fallback with its link shown down
            frame = t[t.rfind("fedgrid run"):]
            return "link_fault: link_down on G6<->center" in frame and all_generators_shown(t) and \
                re.search(r"\nG6\s+DPFL\s.*\sdown\s", frame)

        text = term.read_until(g6_cut_off, 120)
        frame = text[text.rfind("fedgrid run"):]
        assert "phase: execution" in frame and re.search(r"t = [\d.]+ / 300 s \(stepping\)", frame)
        assert re.search(r"\nG5\s+CPFL\s.*\sok\s", frame)
        assert re.search(r"omega trend \(±[\d.e-]+ rad/s\)", frame)  # one scale for every row, shown
        term.type(b"q")
        assert term.wait(10) == 0
        term.drain()
        assert term.raw.rstrip().endswith(b"\x1b[?25h")  # the cursor is shown again
        assert term.line_discipline_restored()  # and the terminal is usable
    finally:
        term.close()
    # a second observer, left with Ctrl-C
    info = processes(logs / "watched")
    term = Terminal([cli_exe(), "monitor", "--run", info["run_id"], "--connect", info["endpoint"], "--logs", str(logs)])
    try:
        term.read_until(all_generators_shown, 60)
        term.proc.send_signal(signal.SIGINT)
        assert term.wait(10) == 0
        term.drain()
        assert term.raw.rstrip().endswith(b"\x1b[?25h") and term.line_discipline_restored()
    finally:
        term.close()
    assert up.poll() is None  # the observers never disturbed the run


DEAD = re.compile(r"no telemetry for \d+ s: the run has ended or died; last seen phase execution at t = [\d.]+ s "
                  r"\(\d\d:\d\d:\d\d\)")


def test_the_monitor_says_a_run_killed_under_it_has_ended_or_died_and_leaves_on_q(watched):
    up, logs = watched
    term = Terminal([cli_exe(), "monitor", "--logs", str(logs)])
    try:
        def stepping(t):
            frame = t[t.rfind("fedgrid run"):]
            return "phase: execution" in frame and "(stepping)" in frame and all_generators_shown(t)

        term.read_until(stepping, 120)
        assert "ended or died" not in term.text  # a live run is never said to be dead
        info = processes(logs / "watched")
        up.kill()  # testbed up dies without a word, and then every process of its group
        up.wait(10)
        for pid in info["pids"].values():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        wait_for(lambda: not any(pid_alive(pid) for pid in info["pids"].values()), 10, "the group to die")
        assert_group_gone(info)
        text = term.read_until(DEAD.search, 30)
        frame = text[text.rfind("fedgrid run"):]
        assert DEAD.search(frame), frame  # in the view drawn now, not only in an earlier frame
        # said once the quiet it measured reached SILENT_S, not before (when exactly, on a virtual
        # clock: tests/unit/test_monitor.py)
        quiet = int(re.search(r"no telemetry for (\d+) s", text).group(1))
        assert quiet >= SILENT_S, text[-2000:]
        assert term.proc.poll() is None  # a dead run stays on the screen, said so, until q
        term.type(b"q")
        assert term.wait(15) == 0
        term.drain()
        assert term.raw.rstrip().endswith(b"\x1b[?25h") and term.line_discipline_restored()
    finally:
        term.close()


def test_the_monitor_flags_the_client_a_robust_rule_excludes(tmp_path):
    """A sign-flipping G6 under Krum, watched through a real terminal while the federation
    trains: the monitor names it flagged, with the rule and the round. The training is long
    (5000 small rounds, ~40 a second here) so that the monitor attaches while it runs; the
    run is stopped with Ctrl-C once the flag is seen."""
    raw = {"name": "flagged", "plant": {"horizon": 3.0}, "grid": {"fault": "F2"}, "deployment": {"default": "nn"},
           "training": {"horizon": 3.0, "hidden": [4], "degree": 2, "batch_size": 64, "epochs": 1},
           "federation": {"rounds": 5000, "clients": ["G2", "G3", "G4", "G5", "G6"], "strategy": "krum"},
           "adversaries": [{"gen": "G6", "attack": "sign_flip", "rounds": [1, 5000]}]}
    f = write_scenario(tmp_path / "flagged.yaml", raw)
    logs = tmp_path / "logs"
    up = start_up(f, logs / "flagged", "--retrain")
    with stopped_at_exit(up):
        wait_for(lambda: (logs / "flagged" / "processes.json").exists(), 60, "the run to start")
        term = Terminal([cli_exe(), "monitor", "--logs", str(logs)])
        try:
            flag = re.compile(r"flagged \(excluded by krum in round \d+\): [G0-9, ]*\bG6\b")
            text = term.read_until(lambda t: flag.search(t[t.rfind("fedgrid run"):]), 120)
            frame = text[text.rfind("fedgrid run"):]
            assert re.search(r"FL: round \d+ / 5000 done", frame)  # the training's line (the phase may not be shown yet)
            term.type(b"q")
            assert term.wait(10) == 0
        finally:
            term.close()
        info = processes(logs / "flagged")
        assert up.poll() is None  # still training: the flag was seen live
        stop_with_sigint(up)
    assert_group_gone(info)
