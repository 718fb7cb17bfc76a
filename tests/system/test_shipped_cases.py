"""The shipped cases beyond IEEE 39 under ``testbed up`` and ``testbed run``: Kundur's two
areas (4 machines) under CPFL and DPFL and with a federated training (IIWFedAvg, the
default), NPCC (46 machines) under CPFL and DPFL; the same trajectory (and model) both ways, bit
for bit. (NPCC's federated training under both: measured, docs/results.md, "Other grids".)
Through the orchestrator's and the pipeline's functions (what the CLI calls), to keep the
processes this test starts to the run's own."""

import json

import numpy as np
import pytest

from fedgrid.agents.policy import load_model
from fedgrid.testbed.contracts.scenario import parse_scenario
from tests.support import assert_group_gone, processes, run_and_up


def _both(raw: dict, tmp_path, retrain: bool = False):
    sc = parse_scenario(raw)
    run_and_up(sc, tmp_path, retrain)
    with np.load(tmp_path / "up" / "trajectory.npz") as b:
        gens = list(b["gens"])
    metrics = json.loads((tmp_path / "up" / "metrics.json").read_text())
    assert metrics == json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert_group_gone(processes(tmp_path / "up"))
    return sc, metrics, gens


@pytest.mark.parametrize("mode", ["cpfl", "dpfl"])
def test_kundur_under_up_is_the_run(tmp_path, mode):
    raw = {"name": f"kundur_{mode}", "plant": {"horizon": 5.0, "metrics_window": 5.0},
           "grid": {"case": "kundur", "fault": "F1"}, "deployment": {"default": mode}}
    sc, metrics, gens = _both(raw, tmp_path)
    assert gens == ["G1", "G2", "G3", "G4"] and sc.reference == "G1" and sc.agents == ("G2", "G3", "G4")
    assert metrics["synchronous"] is True
    assert set(processes(tmp_path / "up")["pids"]) >= {"plant", "center", "agent/G2", "agent/G3", "agent/G4"}


def test_a_federation_trains_on_kundur_under_up_as_under_run(tmp_path):
    raw = {"name": "kundur_fl", "plant": {"horizon": 3.0, "metrics_window": 3.0},
           "grid": {"case": "kundur", "fault": "F2"}, "deployment": {"default": "nn"},
           "training": {"fault": "F1", "horizon": 5.0, "hidden": [4], "degree": 2, "batch_size": 64},
           "federation": {"rounds": 2}}
    sc, _, _ = _both(raw, tmp_path, retrain=True)
    assert sc.federation.strategy == "iiwfedavg" and sc.federation.clients == ("G2", "G3", "G4")
    ran, upped = (load_model(tmp_path / d / "model.npz")[1] for d in ("run", "up"))
    assert all(np.array_equal(ran[k], upped[k]) for k in ran)
    rounds = [json.loads(line) for line in (tmp_path / "up" / "fl_rounds.jsonl").read_text().splitlines()]
    h = {"G2": 58.5, "G3": 55.575, "G4": 55.575}  # H on 100 MVA: 6.5 and 6.175 s on 900 MVA
    assert rounds[0]["weights"] == pytest.approx({g: v / sum(h.values()) for g, v in h.items()})
    with np.load(tmp_path / "up" / "trajectory.npz") as tr:
        assert set(tr["source"][80:, 1:].ravel()) == {3}  # the learned controllers at G2..G4


@pytest.mark.parametrize("mode", ["cpfl", "dpfl"])
def test_npcc_46_machines_under_up_is_the_run(tmp_path, mode):
    raw = {"name": f"npcc_{mode}", "plant": {"horizon": 1.0, "metrics_window": 1.0},
           "grid": {"case": "npcc", "fault": "F1"}, "deployment": {"default": mode}}
    sc, metrics, gens = _both(raw, tmp_path)
    assert len(gens) == 46 and sc.reference == "G25" and len(sc.agents) == 45
    assert len(processes(tmp_path / "up")["pids"]) >= 48  # plant, center, aggregator, 45 agents
