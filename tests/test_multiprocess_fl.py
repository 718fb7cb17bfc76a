"""`testbed up` with federated training: real processes over a real Zenoh router on loopback."""

import json
import os
import re
import signal

import numpy as np
import pytest
import yaml

from agents.policy import load_model
from testbed.rundir import read_run_dir

from conftest import SCENARIOS, cli_exe, pid_alive, run_cli, run_in_pty, wait_for, write_scenario
from test_multiprocess import assert_group_gone, processes, start_up, stopped_at_exit


def shipped_with_short_training(name: str, **training) -> dict:
    """A shipped full-decentral scenario with a short, quick training (the execution as shipped)."""
    raw = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    raw["training"].update({"horizon": 20.0, "hidden": [8], "epochs": 2, "batch_size": 128, **training})
    raw["federation"]["rounds"] = 3
    return raw


def same_model(a, b) -> bool:
    pa, pb = load_model(a)[1], load_model(b)[1]
    return pa.keys() == pb.keys() and all(np.array_equal(pa[k], pb[k]) for k in pa)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """F2 fully decentralized: trained and executed in one process, then everything again as
    separate processes (``--retrain``: its own collection and rounds)."""
    tmp = tmp_path_factory.mktemp("fl")
    f = write_scenario(tmp / "f2.yaml", shipped_with_short_training("f2_full_decentral"))
    ref = run_cli("run", str(f), "--out", str(tmp / "ref"), timeout=600)
    assert ref.returncode == 0, ref.stderr
    # on a real terminal, as a user runs it: progress bars per phase
    code, output = run_in_pty([cli_exe(), "up", str(f), "--out", str(tmp / "up"), "--retrain"], timeout=900)
    assert code == 0, output[-3000:]
    return tmp / "ref", tmp / "up", output


def test_multiprocess_training_records_every_round_and_checkpoints_it(runs):
    _, up, output = runs
    for bar in (" collect ", "   train ", " execute "):
        assert bar in output and "━━━━" in output
    assert "round 3 / 3 done" in output and "t = 300.00 / 300 s" in output and "100%" in output
    rows = [json.loads(line) for line in (up / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == [1, 2, 3]
    assert all(len(r["participants"]) == 9 for r in rows)
    log = (up / "logs" / "train" / "aggregator.log").read_text()
    assert [int(m) for m in re.findall(r"round (\d+): 9 updates, .*checkpoint written", log)] == [1, 2, 3]
    with np.load(up / "checkpoint.npz") as ck:
        assert int(ck["__round__"]) == 3
    assert all(len(np.load(up / "training" / "data" / f"G{i}.npz")["t"]) == 1926 for i in range(2, 11))


def test_the_processes_make_the_same_model_and_execution_as_one_process(runs):
    ref, up, _ = runs
    assert same_model(ref / "model.npz", up / "model.npz")
    a, b = read_run_dir(ref).trajectory, read_run_dir(up).trajectory
    assert a["t"][-1] == b["t"][-1] == 300.0
    for key in ("delta", "omega", "p_u"):
        assert np.max(np.abs(a[key] - b[key])) <= 1e-9, key
    assert np.array_equal(a["source"], b["source"])
    assert read_run_dir(ref).metrics["average_stability_time_s"] == read_run_dir(up).metrics["average_stability_time_s"]


def test_an_agent_receives_only_its_own_data(runs):
    _, up, _ = runs
    telemetry = json.loads((up / "telemetry.json").read_text())
    for phase in ("collect/", "train/", ""):
        for i in range(2, 11):
            g = f"G{i}"
            got = {k[5:] for k in telemetry[f"{phase}agent/{g}"] if k.startswith("recv:")}
            assert got, (phase, g)
            assert got <= {"ctl/sync", "ctl/end", f"pmu/{g}", f"cmd/{g}", "fl/global", "fl/model"}, (phase, g, got)


def test_sigkill_of_the_aggregator_resumes_after_its_checkpoint(tmp_path):
    raw = shipped_with_short_training("f2_full_decentral", epochs=15, batch_size=64)
    raw["federation"]["rounds"] = 4
    raw["plant"]["horizon"] = 2.0
    f = write_scenario(tmp_path / "kill.yaml", raw)
    out = tmp_path / "kill"
    proc = start_up(f, out, "--retrain")
    with stopped_at_exit(proc):
        rounds = out / "fl_rounds.jsonl"
        wait_for(lambda: rounds.exists() and rounds.read_text().count("\n") >= 1, 300, "the first round")
        info = processes(out)
        assert info["phase"] == "train"
        os.kill(info["pids"]["aggregator"], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stdout[-3000:] + stderr
    assert "aggregator exited (signal SIGKILL); restarted with --resume" in stdout
    log = (out / "logs" / "train" / "aggregator.log").read_text()
    resumed = re.findall(r"resumed from the checkpoint after round (\d+) of 4: round (\d+) is open", log)
    assert len(resumed) == 1 and 1 <= int(resumed[0][0]) < 4 and int(resumed[0][1]) == int(resumed[0][0]) + 1
    rows = [json.loads(line) for line in (out / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == [1, 2, 3, 4]
    events = [e for e in read_run_dir(out).events if e["kind"] == "process_restart"]
    assert len(events) == 1
    # the uninterrupted reference, in one process, from the same data and seeds
    ref = run_cli("run", str(f), "--out", str(tmp_path / "ref"), "--retrain", timeout=600)
    assert ref.returncode == 0, ref.stderr
    assert same_model(tmp_path / "ref" / "model.npz", out / "model.npz")
    assert_group_gone(processes(out))
    assert not pid_alive(info["pids"]["aggregator"])
