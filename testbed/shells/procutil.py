"""Process hygiene for children of ``testbed up``: die with the parent, stop on signals,
stop a child without ever waiting for ever, and the hangs a chaos experiment may inject.

Hang injection (``install_hang_injection``, every ``testbed node``): SIGUSR1 makes the
process deadlock (its main thread blocks on a lock it already holds: state ``S``, no CPU),
SIGUSR2 makes it spin (a busy loop in its main thread: state ``R``, a core at 100 %). Either
way the role stops answering and its heartbeat stops while the process and its Zenoh session
stay up (the runtime's own threads go on: liveliness and the transport lease look healthy).
Only a process allowed to signal it (the same user) can inject them, as it could SIGKILL it.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time

PR_SET_PDEATHSIG = 1
DEADLOCK_SIGNAL = signal.SIGUSR1
SPIN_SIGNAL = signal.SIGUSR2
KILL_WAIT_S = 5.0  # s a child gets to be gone after SIGKILL; longer: it cannot die (frozen, in state D)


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


def proc_stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (the state letter first), or None
    if there is no such process."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def proc_state(pid: int) -> str | None:
    """The kernel's state letter of ``pid`` (``R``, ``S``, ``D``, ``T``, ``Z``...), or None."""
    fields = proc_stat(pid)
    return fields[0] if fields else None


def reap(proc: subprocess.Popen, timeout: float) -> int | None:
    """Wait at most ``timeout`` s for ``proc`` to end: its return code, or None if it is still there."""
    try:
        return proc.wait(timeout=max(0.0, timeout))
    except subprocess.TimeoutExpired:
        return None


def kill(proc: subprocess.Popen, wait: float = KILL_WAIT_S) -> int | None:
    """SIGKILL ``proc`` and wait at most ``wait`` s: its return code, or None if it did not
    die (a frozen process keeps a SIGKILL pending until it is thawed)."""
    signal_process(proc, signal.SIGKILL)
    return reap(proc, wait)


def stop(proc: subprocess.Popen, grace: float, wait: float = KILL_WAIT_S, sig: int = signal.SIGTERM) -> int | None:
    """``sig``, ``grace`` s to leave, then SIGKILL and ``wait`` s more: the return code, or
    None if the process is still there after all that (never blocks for longer)."""
    signal_process(proc, sig)
    code = reap(proc, grace)
    return code if code is not None else kill(proc, wait)


def unkillable_line(name: str, proc: subprocess.Popen, wait: float = KILL_WAIT_S) -> str:
    """One line for a child that outlived SIGKILL by ``wait`` s: name, PID and state."""
    state = proc_state(proc.pid) or "?"
    why = " (frozen or blocked in the kernel)" if state == "D" else ""
    return f"{name} (pid {proc.pid}, state {state}{why}) did not die within {wait:.0f} s of SIGKILL: left behind"


def _deadlock() -> None:
    lock = threading.Lock()
    lock.acquire()
    while True:  # a signal handler that raises (SIGTERM: Stop) is the only way out, as from a real deadlock
        lock.acquire()


def _spin() -> None:
    clock = time.monotonic  # a busy loop of bytecode: signal handlers still run (SIGTERM stops it)
    while True:
        clock()


def install_hang_injection(before=None) -> None:
    """SIGUSR1: deadlock the main thread; SIGUSR2: make it spin (see the module docstring).
    ``before()``, if given, runs first (the router closes its Zenoh session: its routing is
    done by the runtime's threads, which a stuck main thread would not stop)."""

    def hang(how):
        def handler(signum, frame):
            if before is not None:
                before()
            how()
        return handler

    signal.signal(DEADLOCK_SIGNAL, hang(_deadlock))
    signal.signal(SPIN_SIGNAL, hang(_spin))
