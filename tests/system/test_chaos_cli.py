"""``testbed chaos`` as a user runs it: bad arguments, a hung run stopped, a survivor told
by pid and start time, and the CI sample of real trials under ``testbed up``."""

import json
import signal
import socket
import subprocess
import sys

import pytest

from fedgrid.testbed.contracts.scenario import load_scenario
from fedgrid.testbed.shells.procutil import stop
from fedgrid.testbed.tools.chaos import runner
from fedgrid.testbed.tools.chaos.checks import check_run
from fedgrid.testbed.tools.chaos.plan import Shot, Trial
from fedgrid.testbed.tools.chaos.record import RunRecord
from fedgrid.testbed.tools.chaos.runner import alive_of, kill_survivors, run_up, start_time
from tests.support import SCENARIOS, freezer_or_skip, pid_alive, run_cli


@pytest.fixture(scope="module")
def plain():
    return load_scenario(SCENARIOS / "f2_cpfl.yaml")


HUNG_UP = """
import json, os, signal, subprocess, sys, time
signal.signal(signal.SIGTERM, signal.SIG_IGN)  # only SIGKILL stops it
run_dir, port = sys.argv[1], sys.argv[2]
kids = [subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"]) for _ in range(2)]
info = {"run_id": "x", "endpoint": f"tcp/127.0.0.1:{port}", "orchestrator": os.getpid(), "phase": "execute",
        "pids": {"router": kids[0].pid, "agent/G2": kids[1].pid}}
with open(os.path.join(run_dir, "processes.json.tmp"), "w") as fh:
    fh.write(json.dumps(info))
os.replace(os.path.join(run_dir, "processes.json.tmp"), os.path.join(run_dir, "processes.json"))
print("up", flush=True)
time.sleep(120)
"""

def test_bad_arguments_exit_2_with_one_line(tmp_path):
    f = SCENARIOS / "f2_cpfl.yaml"
    for args, what in ((["--roles", "agent/G1"], "--roles"), (["--signals", "hup"], "--signals"),
                       ([], "--trials"), (["--trials", "2", "--per-trial", "0"], "--per-trial")):
        r = run_cli("chaos", str(f), *args, "--out", str(tmp_path / "c"))
        assert r.returncode == 2, (args, r.stderr)
        assert r.stderr.strip().startswith(what) and len(r.stderr.strip().splitlines()) == 1
    r = run_cli("chaos", str(tmp_path / "missing.yaml"), "--trials", "1")
    assert r.returncode == 2
    assert not (tmp_path / "c").exists()


def test_a_hung_run_is_stopped_and_no_process_of_it_is_left(tmp_path, plain, monkeypatch):
    stops = []
    monkeypatch.setattr(runner.procutil, "stop", lambda proc, grace, *a, **k: stops.append(grace) or stop(proc, grace, *a, **k))
    script = tmp_path / "hung_up.py"
    script.write_text(HUNG_UP)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    run_dir = tmp_path / "run"
    trial = Trial(1, "execute", (Shot("agent/G2", "kill", 0.2), Shot("center", "kill", 0.3)))
    record = run_up([sys.executable, str(script), str(run_dir), str(port)], run_dir, trial, bound=3.0,
                    stop_grace_s=0.5)
    assert record.hung and record.stdout == "up\n"
    # stopped after the bound (a floor on the runner's own clock, whatever the machine's speed), by the
    # runner: one stop with the grace asked for, then SIGKILL (the stand-in ignores SIGTERM), never its own end
    assert record.wall_s > 3.0 and stops == [0.5] and record.code == -signal.SIGKILL
    assert sorted(record.seen.values()) == ["agent/G2", "orchestrator", "router"]
    assert [(s["victim"], s["sent"], s["missed"]) for s in record.shots] == [
        ("agent/G2", True, None), ("center", False, "no center in processes.json")]
    assert record.fired == ["agent/G2"] and record.endpoint == f"tcp/127.0.0.1:{port}"
    assert not any(pid_alive(pid) for pid, _ in record.seen)  # the router stand-in too, by its pid
    assert record.survivors == [] and record.port_free and record.report is None
    assert check_run(record, plain, 3.0) == ["hang: not ended within 3 s (stopped)"]


def test_a_survivor_is_told_by_pid_and_start_time():
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        st = start_time(p.pid)
        assert st is not None
        assert alive_of({(p.pid, st): "agent/G2", (p.pid, st + 1): "agent/G3"}) == [(p.pid, "agent/G2")]
        record = RunRecord(run_dir=None, seen={(p.pid, st): "agent/G2"})
        kill_survivors(record)
        p.wait(5)
        assert not pid_alive(p.pid) and alive_of(record.seen) == []
    finally:
        p.kill()
        p.wait(timeout=10)
    assert start_time(p.pid) is None


SAMPLE = [(1, ("plant", "stop")), (2, ("router", "stop")), (3, ("agent/G2", "term"))]


@pytest.mark.parametrize("trial,shot", SAMPLE, ids=[f"trial{t}-{v}-{s}" for t, (v, s) in SAMPLE])
def test_the_ci_chaos_sample_holds_every_invariant(tmp_path, trial, shot):
    """The small sample CI runs: the shipped short CPFL scenario, the three trials of seed 24
    (the plant paused, the router paused, SIGTERM to agent G2), each with the baseline, as
    ``--trial I`` replays them (one trial per test: they run side by side)."""
    out = tmp_path / "chaos"
    r = run_cli("chaos", str(SCENARIOS / "chaos" / "cpfl_short.yaml"), "--trial", str(trial), "--seed", "24",
                "--out", str(out), timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    doc = json.loads((out / "chaos.json").read_text())
    assert doc["seed"] == 24 and doc["signals"] == ["kill", "stop", "term"] and doc["roles"] is None
    assert doc["bound_s"] > 30 and doc["baseline"]["invariant_failures"] == []
    (t,) = doc["trials"]
    assert (t["shots"][0]["victim"], t["shots"][0]["signal"]) == shot
    assert t["phase"] == "execute" and t["invariant_failures"] == [], t
    assert "--trial" in t["replay"]
    # a pause of the router or the plant ends the run with exit 1, unless it landed after the
    # plant had written its result (then 0 is right too: check_outcome; seen on a loaded CI)
    if shot[0] in ("plant", "router") and t["shots"][0]["sent"]:
        assert t["exit_code"] == 1 or (t["shots"][0].get("after_end") and t["exit_code"] == 0), t
    assert "| 0 (baseline) |" in (out / "chaos.md").read_text()
    # a passing trial's run directory is gone; the baseline's and the shared cache stay
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["trial-000"]
    assert (out / "runs" / "trial-000" / "metrics.json").exists()


def test_a_chaos_trial_that_freezes_an_agent_holds_every_invariant(tmp_path):
    """``--signals freeze,deadlock,spin``: the plan of seed 39 freezes agent G3 (the cgroup
    freezer: state D, a SIGKILL pending until the thaw); the run carries it, ``testbed up``
    returns, the thaw leaves nothing of the group."""
    freezer_or_skip()
    out = tmp_path / "chaos"
    r = run_cli("chaos", str(SCENARIOS / "chaos" / "cpfl_short.yaml"), "--trials", "1", "--seed", "39",
                "--signals", "freeze,deadlock,spin", "--out", str(out), "--keep", timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    doc = json.loads((out / "chaos.json").read_text())
    assert doc["signals"] == ["freeze", "deadlock", "spin"]
    (trial,) = doc["trials"]
    shot = trial["shots"][0]
    assert (shot["victim"], shot["signal"]) == ("agent/G3", "freeze") and trial["invariant_failures"] == [], trial
    if shot["sent"] and trial["exit_code"] == 0:
        outcome = json.loads((out / "runs" / "trial-001" / "outcome.json").read_text())
        # frozen while the run went on: called hung and left behind; frozen as it ended: left behind by the stop
        assert [u["process"] for u in outcome["unkillable"]] == ["agent/G3"], outcome
