"""`testbed monitor` in a real pseudo-terminal, attached to a running `testbed up`."""

import os
import pty
import re
import select
import subprocess
import time

from fedgrid.testbed.tools.monitor import MonitorState, render, sparkline
from tests.support import stop_with_sigint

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




def test_the_view_from_state_alone():
    st = MonitorState("r1")
    st.on_event("phase", "train", None)
    st.on_telemetry("aggregator", {"phase": "train", "round": 3, "rounds": 20, "participants": 8, "last_loss": 2.5e-4,
                                   "weight:G10": 0.1486, "updates_in": 2})
    st.on_alive("agent/G3", True)
    st.on_event("process_killed", "aggregator killed (SIGKILL)", None)
    from rich.console import Console

    console = Console(width=140, record=True)
    console.print(render(st))
    text = console.export_text()
    assert "federated training, round 4 of 20 (3 done)" in text
    assert "participants 8" in text and "G10 0.149" in text and "aggregator killed" in text
    assert sparkline([0, 1, 2, 3]) == "▁▃▆█" and sparkline([]) == ""


def test_an_agent_gone_mid_run_is_offline_and_at_the_end_the_last_source_stays():
    from rich.console import Console

    st = MonitorState("r2")
    st.on_event("phase", "execute", None)
    for g in range(2, 11):
        st.on_alive(f"agent/G{g}", True)
    st.on_telemetry("plant", {"state": "stepping", "t": 3.0, "horizon": 20.0, **{f"src:G{g}": "nn" for g in range(1, 11)}})
    st.on_alive("agent/G9", False)
    assert st.source("G9") == "offline" and st.source("G8") == "NN"
    for g in range(2, 11):
        st.on_alive(f"agent/G{g}", False)
    st.on_telemetry("plant", {"state": "done", "t": 20.0, "horizon": 20.0, **{f"src:G{g}": "nn" for g in range(1, 11)}})
    assert {st.source(f"G{g}") for g in range(2, 11)} == {"NN"}
    console = Console(width=140, record=True)
    console.print(render(st, hint="Ctrl-C: stop the run"))
    assert console.export_text().rstrip().endswith("Ctrl-C: stop the run")
