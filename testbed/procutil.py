"""Process hygiene for children of ``testbed up``: die with the parent, stop on signals."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask the kernel to SIGTERM this process when its parent dies (Linux), if the parent's
    pid is in FEDGRID_PARENT_PID; exit at once if the parent is already gone."""
    parent = os.environ.get("FEDGRID_PARENT_PID")
    if not parent:
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
    if os.getppid() != int(parent):
        sys.exit(1)


class Stop(Exception):
    """Raised in the main thread by SIGTERM / SIGINT."""


def raise_on_signals() -> None:
    def handler(signum, frame):
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
