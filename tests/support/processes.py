"""Processes in tests: the CLI as a user runs it, waits, a pseudo-terminal, stopping and
checking that nothing is left, CPU hogs and the cgroup freezer."""

import json
import os
import pty
import select
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from fedgrid.testbed.shells import freezer
from fedgrid.testbed.shells.procutil import stop, unkillable_line


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 120, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run the installed ``testbed`` console script (as a user would; ``env``: added variables)."""
    exe = shutil.which("testbed") or str(Path(sys.executable).parent / "testbed")
    return subprocess.run([exe, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env=None if env is None else {**os.environ, **env})


def cli_exe() -> str:
    return shutil.which("testbed") or str(Path(sys.executable).parent / "testbed")


def wait_for(predicate, timeout: float, what: str, interval: float = 0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def pid_alive(pid: int) -> bool:
    """True if ``pid`` is a live (non-zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def session_members(sid: int) -> list[int]:
    """The pids of the live processes in session ``sid``."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                out.append(int(d))
    return out


def run_in_pty(argv: list[str], timeout: float, cwd: Path | None = None) -> tuple[int, str]:
    """Run ``argv`` with a real pseudo-terminal as its stdin/stdout/stderr; (exit code, output)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, cwd=cwd, close_fds=True,
                            env={**os.environ, "COLUMNS": "160", "TERM": "xterm-256color"})
    os.close(slave)
    chunks, end = [], time.monotonic() + timeout
    try:
        while time.monotonic() < end:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:  # the child closed the terminal
                    data = b""
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
    finally:
        stop_with_sigint(proc)
        os.close(master)
    return proc.returncode, b"".join(chunks).decode(errors="replace")


def stop_with_sigint(proc: subprocess.Popen, grace: float = 30) -> None:
    """SIGINT (the orchestrator stops its group), SIGKILL if that takes longer than ``grace``;
    never waits for ever (a process that outlives its SIGKILL fails the test, by PID and state)."""
    if proc.poll() is None and stop(proc, grace, sig=signal.SIGINT) is None:
        raise AssertionError(unkillable_line(" ".join(map(str, proc.args[:3])), proc))


def start_up(scenario_file, out, *extra):
    return subprocess.Popen([cli_exe(), "up", str(scenario_file), "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@contextmanager
def stopped_at_exit(*procs):
    """Whatever happens in the block, the processes are stopped afterwards (SIGINT: the
    orchestrator stops its group; SIGKILL if that takes too long)."""
    try:
        yield
    finally:
        for p in procs:
            stop_with_sigint(p)


def processes(out):
    return json.loads((out / "processes.json").read_text())


def assert_group_gone(info):
    for name, pid in info["pids"].items():
        assert not pid_alive(pid), f"{name} (pid {pid}) still alive"


def port_of(endpoint):
    return int(endpoint.rsplit(":", 1)[1])


@contextmanager
def cpu_hogs(n: int = 2):
    """``n`` busy processes beside the block (a loaded machine), stopped by their own handles."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield hogs
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait(timeout=10)


def freezer_or_skip(version: str | None = None) -> str:
    """The cgroup freezer version the tests can use (v1 by default), or skip with the reason."""
    found, why = freezer.available(version or freezer.V1)
    if found is None or (version is not None and found != version):
        pytest.skip(f"no cgroup freezer {version or ''}: {why}")
    return found


def session_as(out, user: str, endpoint: str | None = None):
    """A Zenoh session signed in as ``user`` of the running run in ``out`` (its secrets.json)."""
    from fedgrid.testbed.contracts.access import SECRETS_FILE, load_secrets
    from fedgrid.testbed.shells.bus import open_client

    info = processes(out)
    return open_client(endpoint or info["endpoint"], load_secrets(Path(out) / SECRETS_FILE).credential(user))


def wait_for_plant_step(out, step: int, timeout: float) -> int:
    """Block until the running run in ``out`` has stepped to ``step`` (the plant's telemetry,
    read with the monitor's credential); its step then."""
    import threading

    from fedgrid.testbed.contracts import wire
    from fedgrid.testbed.shells.bus import key

    seen, reached = [0], threading.Event()

    def on_telemetry(sample):
        k = wire.decode(sample.payload.to_bytes()).body["stats"].get("step") or 0
        seen[0] = max(seen[0], k)
        if k >= step:
            reached.set()

    with session_as(out, "monitor") as monitor:
        sub = monitor.declare_subscriber(key(processes(out)["run_id"], "telemetry/plant"), on_telemetry)
        ok = reached.wait(timeout)
        sub.undeclare()
    assert ok, f"the plant did not reach step {step} within {timeout} s (last seen {seen[0]})"
    return seen[0]
