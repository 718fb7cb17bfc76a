"""An attacked scenario is the same under ``testbed up`` as under ``testbed run``, bit for
bit: a Byzantine FL client (G3, sign flip in round 2), false data on G4's own PMU and a
compromised G2 inverting its set-point, each carried out by that generator's own agent
process, a normal one (``testbed node agent/G3`` with its own credential)."""

import json

import numpy as np

from fedgrid.agents.policy import load_model
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.tools.report import make_report
from tests.support import run_and_up

RAW = {"name": "attacked", "plant": {"horizon": 3.0}, "grid": {"fault": "F2"},
       "deployment": {"default": "dpfl", "G3": "nn"},
       "training": {"horizon": 3.0, "hidden": [4], "degree": 2, "batch_size": 64},
       "federation": {"rounds": 2, "clients": ["G2", "G3", "G4"], "strategy": "median"},
       "adversaries": [{"gen": "G3", "attack": "sign_flip", "rounds": [2, 2]},
                       {"gen": "G4", "attack": "bias", "value": 0.05, "window": [0.5, 2.0]},
                       {"gen": "G2", "attack": "invert", "window": [1.0, 2.0]}]}


def test_an_attacked_scenario_is_the_same_under_run_and_up(tmp_path):
    run_and_up(parse_scenario(RAW), tmp_path, retrain=True)
    ran, upped = (load_model(tmp_path / d / "model.npz")[1] for d in ("run", "up"))
    assert all(np.array_equal(ran[k], upped[k]) for k in ran)
    rounds = [json.loads(line) for line in (tmp_path / "up" / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rounds] == [1, 2]
    metrics = json.loads((tmp_path / "up" / "metrics.json").read_text())
    assert metrics["adversaries"]["attacks"][0] == "sign_flip by G3 in rounds 2..2"
    assert set(metrics["adversaries"]["attacked"]) == {"G2", "G4"}
    # the liars are the run's own agent processes (one each, started like every other), and say what they did
    pids = json.loads((tmp_path / "up" / "processes.json").read_text())["pids"]
    assert {"agent/G2", "agent/G3", "agent/G4"} <= set(pids) and len(set(pids.values())) == len(pids)
    stats = json.loads((tmp_path / "up" / "telemetry.json").read_text())
    assert stats["agent/G2"]["lies"] == 100 and stats["agent/G2"]["mode"] == "dpfl"
    assert stats["agent/G4"]["false_frames"] == 150 and stats["agent/G5"]["lies"] == 0
    assert stats["train/agent/G3"]["poisoned"] == 1 and stats["train/agent/G2"]["poisoned"] == 0
    # the report lists the attacks and what the rule made of them, and shades their windows
    report = make_report(tmp_path / "up").read_text()
    assert "## Adversaries" in report and "- sign_flip by G3 in rounds 2..2" in report
    assert "| 2 | G3 |" in report and "| G2 |" in report and "| G4 |" in report
    assert (tmp_path / "up" / "figures" / "sources.png").stat().st_size > 10_000
