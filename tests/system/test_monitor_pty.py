"""`testbed monitor` in a real pseudo-terminal, attached to a running `testbed up`."""

import os
import pty
import re
import select
import signal
import subprocess
import time

from tests.support import cli_exe, processes, start_up, stop_with_sigint, stopped_at_exit, wait_for, write_scenario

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


def test_the_monitor_shows_phase_generators_and_a_link_down_and_leaves_cleanly(tmp_path):
    # long enough that the run is still stepping, with G6's link down, when both observers
    # are done on a fast idle machine (60 s simulated took under 50 s of wall time here); the
    # test stops it at the end. The link goes down at 30 s simulated: the monitor sees only the
    # events after it attached, and with two CPU hogs beside the suite its start-up outlasted
    # 8 s simulated (~4 s of wall time at 2x real time)
    raw = {"name": "watched", "plant": {"horizon": 300.0}, "grid": {"fault": "F2"},
           "network": [{"kind": "link_down", "link": "G6<->center", "window": [30.0, 280.0]}]}
    f = write_scenario(tmp_path / "watched.yaml", raw)
    logs = tmp_path / "logs"
    up = start_up(f, logs / "watched")
    with stopped_at_exit(up):
        wait_for(lambda: (logs / "watched" / "processes.json").exists(), 60, "the run to start")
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
        assert up.poll() is None  # the observers never disturbed the run (it is stopped here, by SIGINT)

