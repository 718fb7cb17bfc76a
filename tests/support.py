"""Helpers shared by the tests (imported as ``tests.support``; fixtures live in conftest.py)."""

import json
import os
import pty
import select
import shutil
import signal
import struct
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml

from fedgrid.testbed.shells import freezer
from fedgrid.testbed.shells.procutil import stop, unkillable_line

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 120, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run the installed ``testbed`` console script (as a user would; ``env``: added variables)."""
    exe = shutil.which("testbed") or str(Path(sys.executable).parent / "testbed")
    return subprocess.run([exe, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env=None if env is None else {**os.environ, **env})


def cli_exe() -> str:
    return shutil.which("testbed") or str(Path(sys.executable).parent / "testbed")


def write_scenario(path: Path, raw: dict) -> Path:
    path.write_text(yaml.safe_dump(raw))
    return path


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


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def session_as(out, user: str, endpoint: str | None = None):
    """A Zenoh session signed in as ``user`` of the running run in ``out`` (its secrets.json)."""
    from fedgrid.testbed.contracts.access import SECRETS_FILE, load_secrets
    from fedgrid.testbed.shells.bus import open_client

    info = processes(out)
    return open_client(endpoint or info["endpoint"], load_secrets(Path(out) / SECRETS_FILE).credential(user))


def small_run(name: str, **extra) -> dict:
    """A 6 s F2 scenario under CPFL (a raw mapping), with ``extra`` keys on top."""
    return {"name": name, "plant": {"horizon": 6.0}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}, **extra}


def write_mixed_set(d: Path) -> Path:
    """Three small runs in ``d``: a (a link down, in one process), b (DPFL, in one process),
    c (a center outage: under ``up``)."""
    d.mkdir(parents=True, exist_ok=True)
    write_scenario(d / "a.yaml", small_run("a", network=[{"kind": "link_down", "link": "G6<->center", "window": [1.0, 3.0]}]))
    write_scenario(d / "b.yaml", small_run("b", deployment={"default": "dpfl"}))
    write_scenario(d / "c.yaml", small_run("c", outages=[{"process": "center", "action": "kill", "at": 1.0}]))
    return d


def assert_same_results(reference: Path, other: Path) -> None:
    """Two experiments of ``write_mixed_set``: the same rows in the same order, and the
    in-process runs' trajectories bit for bit."""
    import numpy as np

    rows = [json.loads((p / "summary.json").read_text())["rows"] for p in (reference, other)]
    assert [r["scenario"] for r in rows[1]] == ["a", "b", "c"]
    for r_row, o_row in zip(*rows):
        for key in ("status", "engine", "average_stability_time_s", "messages_dropped", "fell_back"):
            assert r_row[key] == o_row[key], (r_row["scenario"], key)
    for name in ("a", "b"):
        with np.load(reference / name / "trajectory.npz") as x, np.load(other / name / "trajectory.npz") as y:
            assert np.array_equal(x["delta"], y["delta"])


LONG_RUNS = ("long1", "long2", "long3")


def write_long_set(d: Path) -> Path:
    """Three 300 s runs under ``up`` (a center outage at 200 s makes them ``up`` runs) in
    ``d``: a sweep to interrupt."""
    d.mkdir(parents=True, exist_ok=True)
    for name in LONG_RUNS:
        write_scenario(d / f"{name}.yaml", {**small_run(name, outages=[{"process": "center", "action": "kill", "at": 200.0}]),
                                           "plant": {"horizon": 300.0}})
    return d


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
