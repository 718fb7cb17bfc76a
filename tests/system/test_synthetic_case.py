"""Another grid: the 3-machine case of tests/unit/test_generators.py, written as CSV files,
run by ``testbed up`` (real processes over Zenoh on loopback, the children loading the
scenario's case) and by ``testbed run``: the same trajectory, three generator columns."""

import numpy as np
import pytest

from fedgrid.testbed.contracts.rundir import read_run_dir
from fedgrid.testbed.runs.run_metrics import generator_runs
from tests.support import assert_group_gone, processes, run_cli, write_scenario
from tests.unit.test_generators import FAULT, write_case


@pytest.mark.parametrize("mode,reference", [("cpfl", None), ("dpfl", None), ("dpfl", "G2")])
def test_up_and_run_give_the_same_trajectory_on_three_machines(tmp_path, mode, reference):
    case = write_case(tmp_path / "grids" / "three")
    grid = {"case": "../grids/three", "fault": FAULT, **({"reference": reference} if reference else {})}
    raw = {"name": f"three_{mode}", "plant": {"horizon": 10.0, "metrics_window": 10.0}, "grid": grid,
           "deployment": {"default": mode}}
    (tmp_path / "scenarios").mkdir()
    f = write_scenario(tmp_path / "scenarios" / "three.yaml", raw)  # grid.case relative to this file
    up_dir, run_dir = tmp_path / "up", tmp_path / "run"
    r = run_cli("up", str(f), "--out", str(up_dir), timeout=600)
    assert r.returncode == 0, r.stderr
    r = run_cli("run", str(f), "--out", str(run_dir))
    assert r.returncode == 0, r.stderr
    up_run, local = read_run_dir(up_dir), read_run_dir(run_dir)
    for run in (up_run, local):
        assert run.scenario["grid"]["case"] == str(case.resolve())
        assert list(run.trajectory["gens"]) == ["G1", "G2", "G3"]
        assert run.trajectory["delta"].shape == (1001, 3) and run.trajectory["source"].shape == (1001, 3)
        assert list(run.metrics["generators"]) == ["G1", "G2", "G3"]
    for key in ("t", "delta", "omega", "p_u", "rocof"):
        assert np.max(np.abs(up_run.trajectory[key] - local.trajectory[key])) <= 1e-9, key
    assert np.array_equal(up_run.trajectory["source"], local.trajectory["source"])
    assert up_run.metrics == local.metrics
    assert [e["kind"] for e in up_run.events] == [e["kind"] for e in local.events]
    ref = reference or "G1"
    agents = [g for g in ("G1", "G2", "G3") if g != ref]
    logs = {p.name for p in (up_dir / "logs").iterdir()}
    assert {f"agent_{g}.log" for g in agents} <= logs and f"agent_{ref}.log" not in logs
    assert set(processes(up_dir)["pids"]) >= {"plant", "center", "aggregator", *(f"agent/{g}" for g in agents)}
    assert_group_gone(processes(up_dir))
    ref_col = ["G1", "G2", "G3"].index(ref)
    k_act = 75  # clearing at 0.75 s
    assert set(local.trajectory["source"][k_act:, ref_col]) == {2}  # the reference under CPFL (its default)
    others = [i for i in range(3) if i != ref_col]
    assert set(local.trajectory["source"][k_act:, others].ravel()) == {1 if mode == "dpfl" else 2}
    assert np.abs(local.trajectory["omega"][-1]).max() < 0.01
    named = generator_runs(tuple(agents), ("G1", "G2", "G3"))  # G2..G3, or G1, G3 around the reference G2
    assert f"average stability time {named}" in r.stdout and f"pole slips against {ref}" in r.stdout
    assert (run_dir / "report.md").exists() and f"over {named}" in (run_dir / "report.md").read_text()


def test_a_federated_run_on_three_machines(tmp_path):
    """Collect, train (IIWFedAvg over G2 and G3 with the case's inertia) and execute in one
    process: the clients and the weights are the case's."""
    import json

    write_case(tmp_path / "three")
    raw = {"name": "three_fl", "plant": {"horizon": 5.0, "metrics_window": 5.0},
           "grid": {"case": "three", "fault": FAULT}, "deployment": {"default": "nn"},
           "training": {"fault": FAULT, "horizon": 5.0, "hidden": [4], "degree": 2}, "federation": {"rounds": 2}}
    f = write_scenario(tmp_path / "fl.yaml", raw)
    out = tmp_path / "run"
    r = run_cli("run", str(f), "--out", str(out), timeout=600)
    assert r.returncode == 0, r.stderr
    rows = [json.loads(line) for line in (out / "fl_rounds.jsonl").read_text().splitlines()]
    assert [row["participants"] for row in rows] == [["G2", "G3"]] * 2
    h = {"G2": 6.4, "G3": 3.01}
    assert rows[0]["weights"] == pytest.approx({g: v / sum(h.values()) for g, v in h.items()})
    run = read_run_dir(out)
    assert run.trajectory["delta"].shape == (501, 3)
    assert set(run.trajectory["source"][75:, 1:].ravel()) == {3}  # nn at G2 and G3
    assert sorted(p.name for p in (out / "training" / "data").iterdir()) == ["G2.npz", "G3.npz"]
