"""`testbed up` with federated training: real processes over a real Zenoh router on loopback."""

import json
import os
import re
import signal

import numpy as np
import pytest

from fedgrid.agents.policy import load_model
from fedgrid.testbed.contracts.rundir import read_run_dir
from tests.support import (
    SMALL_FEDERATION,
    assert_group_gone,
    cli_exe,
    processes,
    run_cli,
    run_in_pty,
    short_training,
    start_up,
    stopped_at_exit,
    wait_for,
    write_scenario,
)

HORIZON = 20.0  # s of execution
ROUNDS = SMALL_FEDERATION["rounds"]


def same_model(a, b) -> bool:
    pa, pb = load_model(a)[1], load_model(b)[1]
    return pa.keys() == pb.keys() and all(np.array_equal(pa[k], pb[k]) for k in pa)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """F2 fully decentralized: trained and executed in one process, then everything again as
    separate processes (``--retrain``: its own collection and rounds)."""
    tmp = tmp_path_factory.mktemp("fl")
    f = write_scenario(tmp / "f2.yaml", short_training("f2_full_decentral", horizon=HORIZON))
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
    assert f"round {ROUNDS} / {ROUNDS} done" in output and f"t = {HORIZON:.2f} / {HORIZON:g} s" in output
    assert "100%" in output
    # the live monitor under the bars, through every phase
    for shown in ("fedgrid run", "phase: data collection", "phase: federated training", "phase: execution", "FL: round"):
        assert shown in output, shown
    rows = [json.loads(line) for line in (up / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == list(range(1, ROUNDS + 1))
    assert all(len(r["participants"]) == 9 for r in rows)
    log = (up / "logs" / "train" / "aggregator.log").read_text()
    assert [int(m) for m in re.findall(r"round (\d+): 9 updates, .*checkpoint written", log)] == list(range(1, ROUNDS + 1))
    with np.load(up / "checkpoint.npz") as ck:
        assert int(ck["__round__"]) == ROUNDS
    assert all(len(np.load(up / "training" / "data" / f"G{i}.npz")["t"]) == 926 for i in range(2, 11))  # 10 s from 0.75 s


def test_the_processes_make_the_same_model_and_execution_as_one_process(runs):
    ref, up, _ = runs
    assert same_model(ref / "model.npz", up / "model.npz")
    a, b = read_run_dir(ref).trajectory, read_run_dir(up).trajectory
    assert a["t"][-1] == b["t"][-1] == HORIZON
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


def test_aggregator_outage_finishes_every_round_with_the_uninterrupted_model(tmp_path):
    """The scenario kills the aggregator after round 2 (back 3 s later: it resumes from its
    checkpoint). Every round is recorded once, and the model is that of an uninterrupted run
    (every client took part in every round: a restarted aggregator waits for every client
    that is there)."""
    # 100 local epochs: rounds of about half a second, so that the kill lands before the last
    # round has closed (the training kernel runs an epoch of these 925 samples in a millisecond)
    raw = short_training("f2_full_decentral", horizon=2.0, training={"epochs": 100}, federation={"rounds": 4})
    raw["outages"] = [{"process": "aggregator", "action": "kill", "after_round": 2, "back_after_s": 3.0}]
    f = write_scenario(tmp_path / "kill.yaml", raw)
    out = tmp_path / "kill"
    proc = start_up(f, out)
    with stopped_at_exit(proc):
        stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stdout[-3000:] + stderr
    assert "aggregator killed (SIGKILL): kill aggregator after round 2, back 3 s later" in stdout
    assert "aggregator restarted with --resume" in stdout
    log = (out / "logs" / "train" / "aggregator.log").read_text()
    resumed = re.findall(r"resumed from the checkpoint after round (\d+) of 4: round (\d+) is open", log)
    assert len(resumed) == 1 and 2 <= int(resumed[0][0]) < 4 and int(resumed[0][1]) == int(resumed[0][0]) + 1
    rows = [json.loads(line) for line in (out / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == [1, 2, 3, 4] and all(len(r["participants"]) == 9 for r in rows)
    run = read_run_dir(out)
    outages = [(e["kind"], e["process"]) for e in run.events if e["kind"].startswith("process_")]
    assert sorted(outages) == [("process_killed", "aggregator"), ("process_restarted", "aggregator")]
    back = {e["process"]: e["what"] for e in run.events if e["kind"] == "process_restarted"}
    assert back["aggregator"] == f"aggregator restarted with --resume: resumes at round {resumed[0][1]}"
    training = run.metrics["communication"]["training"]
    assert training == {"rounds": 4, "participants": [9, 9, 9, 9], "partial_rounds": [], "contiguous": True}
    # the uninterrupted reference, in one process, from the same data and seeds
    del raw["outages"]
    ref_file = write_scenario(tmp_path / "ref.yaml", raw)
    ref = run_cli("run", str(ref_file), "--out", str(tmp_path / "ref"), "--retrain", timeout=600)
    assert ref.returncode == 0, ref.stderr
    assert same_model(tmp_path / "ref" / "model.npz", out / "model.npz")
    assert_group_gone(processes(out))


def test_an_agent_killed_before_it_joined_is_restarted_and_no_round_waits_for_it(tmp_path):
    """Unscripted: agent G2 killed as soon as the train phase is seen, before it joined (the
    training kernel needs no torch: a client starts and trains in milliseconds, so the
    phase has 20 rounds to outlast the kill). The orchestrator restarts it with its
    recorded data; no round waits its timeout (60 s here) for it; it takes part again; the
    disturbed model is not cached."""
    rounds = 20
    raw = short_training("f2_full_decentral", horizon=2.0, federation={"rounds": rounds, "round_timeout_s": 60.0})
    f = write_scenario(tmp_path / "g2.yaml", raw)
    out = tmp_path / "g2"
    proc = start_up(f, out, "--retrain")
    with stopped_at_exit(proc):
        info = wait_for(lambda: (i := processes_or_none(out)) and i["phase"] == "train" and i, 300, "the train phase")
        os.kill(info["pids"]["agent/G2"], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stdout[-3000:] + stderr
    log = (out / "logs" / "train" / "aggregator.log").read_text()
    # no round reached its timeout: none closed there, none waited again, nobody was found not answering one
    assert "closes at its timeout" not in log and "waiting again" not in log and "did not answer round" not in log
    rows = [json.loads(line) for line in (out / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == list(range(1, rounds + 1))
    assert "G2" in rows[-1]["participants"]  # back in the federation
    run = read_run_dir(out)
    kinds = [(e["kind"], e.get("process")) for e in run.events if e["kind"].startswith("process_")]
    assert ("process_exit", "agent/G2") in kinds and ("process_restarted", "agent/G2") in kinds
    assert "the trained model is not cached" in stdout
    assert (out / "training" / "data" / "G2.npz").exists()
    assert_group_gone(processes(out))


def processes_or_none(out):
    try:
        return processes(out)
    except (OSError, ValueError):
        return None
