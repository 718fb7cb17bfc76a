"""Training on several faults (``training.faults``): one training run per fault, every
client's data set its samples of all of them, the same under ``testbed run`` and
``testbed up``."""

import numpy as np
import pytest
import yaml

from fedgrid.agents.balance import run_starts
from fedgrid.agents.features import LocalData
from fedgrid.agents.policy import load_model
from fedgrid.testbed.contracts.rundir import data_path, read_plant_result, training_run_dir
from fedgrid.testbed.contracts.scenario import load_scenario
from tests.support import run_cli, short_training, write_scenario

FAULTS = ["F1", "T1"]


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    raw = short_training("two_faults", horizon=2.0, training={"faults": FAULTS, "horizon": 5.0},
                         federation={"rounds": 1, "clients": ["G2", "G3", "G4"]})  # small: two phases of processes
    del raw["training"]["fault"]
    return write_scenario(tmp_path_factory.mktemp("faults") / "two_faults.yaml", raw)


@pytest.fixture(scope="module")
def ran(scenario_file):
    out = scenario_file.parent / "run"
    done = run_cli("run", str(scenario_file), "--out", str(out), timeout=300)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def upped(scenario_file):
    out = scenario_file.parent / "up"
    done = run_cli("up", str(scenario_file), "--out", str(out), "--retrain", timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def same_data(a: LocalData, b: LocalData) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in LocalData.FIELDS)


def test_each_client_records_both_runs_and_trains_on_all_of_them(ran, scenario_file):
    sc = load_scenario(scenario_file)
    for k, name in enumerate(FAULTS):
        run = training_run_dir(ran, k)
        resolved = yaml.safe_load((run / "scenario.yaml").read_text())
        assert resolved["grid"]["fault"]["name"] == name and resolved["name"] == f"two_faults_training{k + 1}"
        result = read_plant_result(run)
        assert result["status"] == "done" and result["steps"] == round(sc.training.horizon / sc.plant.dt)
    for g in sc.agents:
        parts = [LocalData.load(training_run_dir(ran, k) / "data" / f"{g}.npz") for k in range(len(FAULTS))]
        merged = LocalData.load(data_path(ran, g))
        assert len(merged) == sum(len(p) for p in parts) and all(len(p) > 0 for p in parts)
        assert same_data(merged, LocalData.concat(parts))
        assert run_starts(merged.t).tolist() == [0, len(parts[0])]
        assert not np.array_equal(parts[0].p_a, parts[1].p_a)  # two contingencies, two label streams


def test_up_records_the_same_data_and_makes_the_same_model_as_run(ran, upped, scenario_file):
    sc = load_scenario(scenario_file)
    for g in sc.agents:
        assert same_data(LocalData.load(data_path(upped, g)), LocalData.load(data_path(ran, g)))
        for k in range(len(FAULTS)):
            a = LocalData.load(training_run_dir(upped, k) / "data" / f"{g}.npz")
            assert same_data(a, LocalData.load(training_run_dir(ran, k) / "data" / f"{g}.npz"))
    pa, pb = load_model(ran / "model.npz")[1], load_model(upped / "model.npz")[1]
    assert pa.keys() == pb.keys() and all(np.array_equal(pa[k], pb[k]) for k in pa)
