"""The federated round state machine: acceptance rules, partial rounds, checkpoints, resume."""

import json

import numpy as np
import pytest

from fedgrid.server.rounds import FederatedRounds
from fedgrid.server.strategies import ClientUpdate, FedAvg, IIWFedAvg
from fedgrid.testbed.contracts.rundir import RoundFiles

CLIENTS = ["G2", "G3", "G4"]
H = {"G2": 30.3, "G3": 35.8, "G4": 28.6}
INIT = {"w": np.zeros((2, 2)), "b": np.zeros(3)}


def local(client, rnd, global_params, shift):
    """A deterministic stand-in for local training: move the global model by a client shift."""
    return ClientUpdate(client, rnd, {k: v + shift for k, v in global_params.items()}, 100, 0.1 * shift)


SHIFT = {"G2": 1.0, "G3": 2.0, "G4": 4.0}


def run_rounds(state, until=None):
    while not state.done and (until is None or state.completed < until):
        for c in CLIENTS:
            assert state.offer(local(c, state.current, state.global_params, SHIFT[c])) is None
        assert state.complete()
        state.close()
    return state


def test_rounds_record_and_checkpoint_every_round(tmp_path):
    s = run_rounds(FederatedRounds(IIWFedAvg(H), INIT, CLIENTS, 4, 2, RoundFiles(tmp_path)))
    rows = [json.loads(line) for line in (tmp_path / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == [1, 2, 3, 4]
    assert rows[0]["participants"] == CLIENTS
    assert rows[0]["weights"]["G3"] == pytest.approx(35.8 / (30.3 + 35.8 + 28.6))
    step = sum(H[c] * SHIFT[c] for c in CLIENTS) / sum(H.values())
    assert np.allclose(s.global_params["w"], 4 * step)
    with np.load(tmp_path / "checkpoint.npz") as ck:
        assert int(ck["__round__"]) == 4 and np.allclose(ck["p/w"], s.global_params["w"])


def test_bad_updates_are_rejected_and_change_nothing(tmp_path):
    s = FederatedRounds(FedAvg(), INIT, CLIENTS, 2, 2, RoundFiles(tmp_path))
    good = local("G2", 1, INIT, 1.0)
    assert s.offer(good) is None
    assert s.offer(good) == "duplicate"
    assert s.offer(local("G3", 2, INIT, 1.0)).startswith("stale")
    assert s.offer(local("G9", 1, INIT, 1.0)) == "unknown client"
    assert s.offer(ClientUpdate("G3", 1, {"w": np.zeros((3, 3)), "b": np.zeros(3)}, 1, 0.0)) == "wrong shape for w"
    assert s.offer(ClientUpdate("G3", 1, {"w": np.full((2, 2), np.nan), "b": np.zeros(3)}, 1, 0.0)).startswith("non-finite")
    assert s.offer(ClientUpdate("G3", 1, {"w": np.zeros((2, 2))}, 1, 0.0)) == "wrong parameter names"
    assert list(s.updates) == ["G2"]
    assert s.close() is None  # one update < min_participants 2: the round stays open
    assert s.current == 1
    assert s.offer(local("G4", 1, INIT, 4.0)) is None
    record = s.close()  # at the deadline with two of three
    assert record.participants == ["G2", "G4"] and set(record.weights.values()) == {0.5}
    assert "G3" in record.rejected
    assert np.allclose(s.global_params["w"], 2.5)


def test_resume_after_a_crash_loses_no_round_and_ends_equal(tmp_path):
    reference = run_rounds(FederatedRounds(IIWFedAvg(H), INIT, CLIENTS, 6, 3, RoundFiles(tmp_path / "ref")))
    crashed = run_rounds(FederatedRounds(IIWFedAvg(H), INIT, CLIENTS, 6, 3, RoundFiles(tmp_path / "run")), until=3)
    del crashed  # the aggregator process dies after round 3
    resumed = FederatedRounds.resume(IIWFedAvg(H), INIT, CLIENTS, 6, 3, RoundFiles(tmp_path / "run"))
    assert resumed.current == 4 and len(resumed.history) == 3
    run_rounds(resumed)
    rows = [json.loads(line)["round"] for line in (tmp_path / "run" / "fl_rounds.jsonl").read_text().splitlines()]
    assert rows == [1, 2, 3, 4, 5, 6]
    for k in INIT:
        assert np.array_equal(resumed.global_params[k], reference.global_params[k])


def test_resume_refuses_a_checkpoint_of_another_strategy(tmp_path):
    run_rounds(FederatedRounds(FedAvg(), INIT, CLIENTS, 1, 1, RoundFiles(tmp_path)))
    with pytest.raises(ValueError):
        FederatedRounds.resume(IIWFedAvg(H), INIT, CLIENTS, 2, 1, RoundFiles(tmp_path))


def test_a_crash_between_checkpoint_and_record_loses_no_record(tmp_path):
    run_rounds(FederatedRounds(FedAvg(), INIT, CLIENTS, 5, 3, RoundFiles(tmp_path)), until=3)
    lines = (tmp_path / "fl_rounds.jsonl").read_text().splitlines()
    (tmp_path / "fl_rounds.jsonl").write_text("\n".join(lines[:2]) + "\n")  # round 3 checkpointed, not recorded
    resumed = FederatedRounds.resume(FedAvg(), INIT, CLIENTS, 5, 3, RoundFiles(tmp_path))
    rows = [json.loads(line)["round"] for line in (tmp_path / "fl_rounds.jsonl").read_text().splitlines()]
    assert resumed.completed == 3 and rows == [1, 2, 3]


def test_records_without_any_checkpoint_are_dropped_on_resume(tmp_path):
    (tmp_path / "fl_rounds.jsonl").write_text(json.dumps({"round": 1, "participants": [], "weights": {},
                                                          "mean_local_loss": 0.0, "rejected": {}}) + "\n")
    resumed = run_rounds(FederatedRounds.resume(FedAvg(), INIT, CLIENTS, 2, 3, RoundFiles(tmp_path)))
    rows = [json.loads(line)["round"] for line in (tmp_path / "fl_rounds.jsonl").read_text().splitlines()]
    assert rows == [1, 2] and resumed.done


def test_a_record_written_after_the_last_checkpoint_is_dropped_on_resume(tmp_path):
    s = run_rounds(FederatedRounds(FedAvg(), INIT, CLIENTS, 5, 3, RoundFiles(tmp_path)), until=2)
    with open(tmp_path / "fl_rounds.jsonl", "a") as fh:  # round 3 recorded, then a crash
        fh.write(json.dumps({"round": 3, "participants": [], "weights": {}, "mean_local_loss": 0.0,
                             "rejected": {}}) + "\n")
    resumed = run_rounds(FederatedRounds.resume(FedAvg(), INIT, CLIENTS, 5, 3, RoundFiles(tmp_path)))
    rows = [json.loads(line)["round"] for line in (tmp_path / "fl_rounds.jsonl").read_text().splitlines()]
    assert rows == [1, 2, 3, 4, 5] and resumed.done and s.completed == 2
