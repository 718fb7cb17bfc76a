"""Process hygiene for children of ``testbed up``: die with the parent, stop on signals."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux), if the parent's
    pid is in FEDGRID_PARENT_PID; exit at once if the parent is already gone. SIGKILL, not
    SIGTERM: a process paused with SIGSTOP holds a SIGTERM until it is continued, and an
    orchestrator that died cannot continue it (an orphan that keeps the router's port)."""
    parent = os.environ.get("FEDGRID_PARENT_PID")
    if parent:
        die_with(int(parent))


def die_with(parent: int) -> None:
    """``die_with_parent`` for the parent pid ``parent``."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass
    if os.getppid() != parent:
        sys.exit(1)


class Stop(Exception):
    """Raised in the main thread by SIGTERM / SIGINT; ``exit_code`` is 128 + the signal's
    number, the shell's convention, so that a parent tells "stopped by a signal" from "done"."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.exit_code = 128 + signum


def raise_on_signals() -> None:
    def handler(signum, frame):
        raise Stop(signum)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def signal_process(proc, sig: int) -> None:
    """Send ``sig`` to a child (a ``subprocess.Popen``) by its own PID, unless it has exited."""
    if proc.poll() is None:
        try:
            proc.send_signal(sig)
        except ProcessLookupError:
            pass
