"""``testbed experiment --ray ADDRESS`` against a local Ray instance that this module starts
(``ray start --head --block``, two CPUs, loopback only, token authentication) and stops."""

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from fedgrid.testbed.shells.procutil import stop
from tests.support import (
    assert_group_gone,
    assert_same_results,
    cli_exe,
    pid_alive,
    processes,
    run_cli,
    session_members,
    small_run,
    stopped_at_exit,
    wait_for,
    write_long_set,
    write_mixed_set,
    write_scenario,
)

pytest.importorskip("ray")

HEAD_START_S = 120.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    """(address, environment) of a Ray head with two CPUs on 127.0.0.1. Ray's own single-node
    mode (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``) binds every port to loopback; the token
    sits in a 0600 file. Stopped by its handle (SIGTERM: Ray stops what it started); then
    nothing of its session may be left."""
    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: Ray's unix sockets live under it
    token = temp / "token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
           "RAY_USAGE_STATS_ENABLED": "0"}
    port = free_port()
    ports = [f"--{name}={free_port()}" for name in ("dashboard-agent-listen-port", "dashboard-agent-grpc-port",
                                                    "runtime-env-agent-port", "metrics-export-port",
                                                    "node-manager-port", "object-manager-port")]
    log = open(temp / "head.log", "w")
    head = subprocess.Popen([sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block", "--num-cpus=2",
                             f"--port={port}", "--include-dashboard=false", "--disable-usage-stats",
                             f"--temp-dir={temp / 'r'}", *ports],
                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True)
    try:
        wait_for(lambda: head.poll() is not None or "Ray runtime started" in (temp / "head.log").read_text(),
                 HEAD_START_S, "the Ray head", interval=0.5)
        assert head.poll() is None, (temp / "head.log").read_text()[-3000:]
        yield f"127.0.0.1:{port}", env
    finally:
        stop(head, grace=90)  # SIGTERM, SIGKILL after 90 s; bounded either way
        left = session_members(head.pid)
        for pid in left:  # by pid, members of the session this fixture started; none expected
            os.kill(pid, signal.SIGKILL)
        log.close()
        shutil.rmtree(temp, ignore_errors=True)
        assert not left, f"processes of the Ray head left after its stop: {left}"


def run_ray(env, *args, timeout=600):
    return subprocess.run([cli_exe(), *args], capture_output=True, text=True, env=env, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def test_a_sweep_on_ray_gives_the_serial_results(tmp_path, cluster):
    """Three runs (two in one process, one under ``up``) as Ray tasks on shared storage:
    the rows of a local run, the in-process trajectories bit for bit. The local arm runs
    two jobs at once (``test_experiment.py`` shows that equals the serial run)."""
    address, env = cluster
    d = write_mixed_set(tmp_path / "set")
    serial = run_cli("experiment", str(d), "--out", str(tmp_path / "serial"), "--jobs", "2", timeout=600)
    on_ray = run_ray(env, "experiment", str(d), "--out", str(tmp_path / "ray"), "--ray", address)
    assert serial.returncode == 0 and on_ray.returncode == 0, on_ray.stdout[-3000:] + on_ray.stderr[-3000:]
    assert "3 runs submitted to Ray (2 CPUs in the cluster)" in on_ray.stdout
    summaries = {n: json.loads((tmp_path / n / "summary.json").read_text()) for n in ("serial", "ray")}
    assert summaries["ray"]["runner"] == {"ray": address} and summaries["serial"]["runner"] == {"jobs": 2}
    assert_same_results(tmp_path / "serial", tmp_path / "ray")
    for name in ("a", "b"):
        assert (tmp_path / "ray" / name / "provenance.json").exists()


def test_a_node_without_the_shared_path_ships_the_run_back(tmp_path):
    """The task as a plain function (no Ray): a run directory the task cannot find is run in
    its node's scratch space and comes back as an archive that unpacks into a run directory."""
    from fedgrid.testbed.contracts.rundir import write_scenario as write_resolved
    from fedgrid.testbed.contracts.scenario import parse_scenario
    from fedgrid.testbed.tools import ray_sweep

    staged = tmp_path / "driver_side"
    staged.mkdir()
    write_resolved(staged, parse_scenario(small_run("lonely")).to_dict())
    text = (staged / "scenario.yaml").read_text()
    result = ray_sweep.run_job(str(tmp_path / "not_on_this_node" / "lonely"), str(tmp_path / "cache"), text)
    assert result["code"] == 0 and result["archive"]
    assert not (tmp_path / "not_on_this_node").exists()
    ray_sweep.unpack(result["archive"], tmp_path / "back")
    back = tmp_path / "back"
    assert (back / "scenario.yaml").read_text() == text
    metrics = json.loads((back / "metrics.json").read_text())
    assert json.loads((back / "job.json").read_text())["status"] == "ok" and "average_stability_time_s" in metrics


def test_ctrl_c_cancels_every_ray_task_and_keeps_the_summary(tmp_path, cluster):
    """Three 300 s ``up`` runs on two CPUs: two start, Ctrl-C; exit 130, no process of the
    runs left (each group by pid and start time, and the job processes), the third never ran."""
    address, env = cluster
    d = write_long_set(tmp_path / "set")
    out = tmp_path / "out"
    proc = subprocess.Popen([cli_exe(), "experiment", str(d), "--out", str(out), "--ray", address],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    with stopped_at_exit(proc):
        started = wait_for(lambda: [n for n in ("long1", "long2", "long3") if (out / n / "processes.json").exists()]
                           if len([n for n in ("long1", "long2", "long3") if (out / n / "processes.json").exists()]) >= 2
                           else None, 180, "two runs on Ray")
        infos = [wait_for(lambda n=n: processes(out / n)["pids"].get("plant") and processes(out / n), 60, n) for n in started]
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=180)
    assert proc.returncode == 130, stdout[-2000:] + stderr[-2000:]
    assert "cancelling 3 Ray tasks" in stdout
    for info in infos:
        assert_group_gone(info)
        assert not pid_alive(info["orchestrator"])  # the job process itself
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert [(r["scenario"], r["status"]) for r in rows] == [(n, "interrupted") for n in ("long1", "long2", "long3")]
    never = [n for n in ("long1", "long2", "long3") if n not in started]
    assert all(not (out / n / "processes.json").exists() for n in never)


def test_an_unreachable_cluster_is_one_line_and_exit_2(tmp_path):
    d = tmp_path / "set"
    d.mkdir()
    write_scenario(d / "a.yaml", small_run("a"))
    env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    r = run_ray(env, "experiment", str(d), "--out", str(tmp_path / "out"), "--ray", f"127.0.0.1:{free_port()}", timeout=180)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("--ray 127.0.0.1:")
    assert not (tmp_path / "out").exists()
    r = run_cli("experiment", str(d), "--ray", "auto", "--jobs", "2")
    assert r.returncode == 2 and r.stderr.startswith("--jobs with --ray")
