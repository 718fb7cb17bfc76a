"""`testbed run` with a training section: collect, train, execute in one process; the cache."""

import json
import os
import signal
import subprocess

import numpy as np
import pytest

from fedgrid.agents.policy import load_model
from fedgrid.plant import control
from fedgrid.plant.reduction import Topology
from fedgrid.plant.trajectory import step_index
from fedgrid.testbed.contracts.rundir import data_path, read_run_dir
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.runs.model_cache import model_key
from fedgrid.testbed.shells.phase_roles import build_role, phase_roles, phases
from fedgrid.testbed.shells.procutil import kill
from fedgrid.testbed.shells.workers import WORKERS_ENV
from tests.support import cli_exe, run_cli, session_members, short_training, wait_for, write_scenario
from tests.unit.test_paper_tables import PAPER_WEIGHTS

SMALL = short_training()
ROUNDS = SMALL["federation"]["rounds"]


@pytest.fixture(scope="module")
def trained(small_model):
    """The suite's shared training (a cold `testbed run`, its clients on two worker
    processes): (scenario file, run directory, its stdout)."""
    return small_model.scenario, small_model.run, small_model.stdout


def test_the_rounds_are_recorded_and_checkpointed(trained):
    _, out, stdout = trained
    assert "collect:" in stdout and "train:" in stdout
    assert "global model not in the cache: no model in the cache (" in stdout  # the miss, in one line
    rows = [json.loads(line) for line in (out / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == list(range(1, ROUNDS + 1))
    for r in rows:
        assert r["participants"] == [f"G{i}" for i in range(2, 11)]
        assert {g: round(w, 4) for g, w in r["weights"].items()} == PAPER_WEIGHTS
        assert np.isfinite(r["mean_local_loss"]) and r["rejected"] == {}
    with np.load(out / "checkpoint.npz") as ck:
        assert int(ck["__round__"]) == ROUNDS and str(ck["__strategy__"]) == "iiwfedavg"
        final = {k[2:]: ck[k] for k in ck.files if k.startswith("p/")}
    spec, params, meta = load_model(out / "model.npz")
    assert spec.widths == (4, 8, 1) and meta["rounds"] == ROUNDS
    assert all(np.array_equal(params[k], final[k]) for k in params)
    # the report draws the rounds too
    from fedgrid.testbed.tools.report import FIGURE_PX
    from tests.support import png_size

    assert png_size(out / "figures" / "fl_loss.png") == FIGURE_PX
    assert "## Federated training" in (out / "report.md").read_text()


def test_each_agent_recorded_exactly_its_own_measurements_and_labels(trained, model):
    _, out, _ = trained
    with np.load(out / "training" / "trajectory.npz") as tr:
        delta, omega = tr["delta"], tr["omega"]
    sc = parse_scenario(SMALL).training_scenario()
    k_act = step_index(sc.activation_time, sc.plant.dt)
    post = model.coupling(Topology(frozenset({model.case.find_branch(a, b) for a, b in sc.fault.trip}), ()))
    p_a = np.array([control.accelerating_power(d, *post, model.machines.p_mech) for d in delta[k_act:]])
    for g in [f"G{i}" for i in range(2, 11)]:
        i = sc.generators.index(g)
        with np.load(data_path(out, g)) as d:
            assert len(d["t"]) == len(delta) - k_act == 926
            assert np.array_equal(d["omega"], omega[k_act:, i])
            assert np.array_equal(d["delta_dev"], delta[k_act:, i] - delta[k_act, i])
            assert np.allclose(d["rocof"], (omega[k_act:, i] - omega[k_act - 1:-1, i]) / sc.plant.dt, rtol=0, atol=1e-9)
            assert np.allclose(d["p_a"], p_a[:, i], rtol=0, atol=1e-12)


def test_a_second_run_takes_the_model_from_the_cache_and_retrain_makes_the_same(trained, tmp_path):
    """... also when the clients train one after another in the run's own process."""
    f, first, _ = trained
    warm = run_cli("run", str(f), "--out", str(first.parent / "b"), timeout=300)
    assert warm.returncode == 0 and "from the cache" in warm.stdout and "collect:" not in warm.stdout
    again = run_cli("run", str(f), "--out", str(first.parent / "c"), "--retrain", timeout=300, env={WORKERS_ENV: "1"})
    assert again.returncode == 0 and "collect:" in again.stdout
    a, b, c = (read_run_dir(first.parent / n).trajectory for n in "abc")
    for key in ("delta", "omega", "p_u"):
        assert np.array_equal(a[key], b[key]) and np.array_equal(a[key], c[key])
    assert (a["source"][100:, 1:] == 3).all()  # G2..G10 under "nn" after activation
    for p in (first.parent / "b" / "model.npz", first.parent / "c" / "model.npz"):
        assert all(np.array_equal(v, load_model(first / "model.npz")[1][k]) for k, v in load_model(p)[1].items())


def test_ctrl_c_while_the_workers_train_leaves_no_process(tmp_path):
    """Ctrl-C (SIGINT to the terminal's process group) in the train phase: exit 130, and
    neither the run nor its worker processes are left."""
    long = {**SMALL, "name": "long_fl", "federation": {"rounds": 200}}
    f = write_scenario(tmp_path / "long.yaml", long)
    proc = subprocess.Popen([cli_exe(), "run", str(f), "--out", str(tmp_path / "out")], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            env={**os.environ, WORKERS_ENV: "2"})
    try:
        wait_for(lambda: (tmp_path / "out" / "fl_rounds.jsonl").is_file(), 240, "the first round")
        assert len(session_members(proc.pid)) >= 3  # the run and its two workers (and multiprocessing's tracker)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) == 130
        wait_for(lambda: not session_members(proc.pid), 10, "every process of the run to end")
    finally:
        if proc.poll() is None:
            kill(proc)
        proc.stdout.close()


def test_a_train_workers_setting_that_is_not_a_number_is_one_line_and_exit_2(tmp_path):
    r = run_cli("run", str(write_scenario(tmp_path / "s.yaml", SMALL)), "--out", str(tmp_path / "o"),
                env={WORKERS_ENV: "two"})
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"{WORKERS_ENV}='two': expected a whole number of processes"]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("change", [{"seed": 2}, {"federation": {"rounds": 4}}, {"plant": {"alpha": 0.4}},
                                    {"training": {**SMALL["training"], "rocof": False}},
                                    {"training": {**SMALL["training"], "fault": "F3"}}])
def test_everything_that_shapes_the_model_is_in_its_cache_key(change):
    assert model_key(parse_scenario({**SMALL, **change})) != model_key(parse_scenario(SMALL))


def test_execution_settings_are_not_in_the_cache_key():
    same = {**SMALL, "name": "other", "grid": {"fault": "F4"}, "plant": {"horizon": 300.0},
            "deployment": {"default": "cpfl"}, "runtime": {"step_deadline_s": 5.0}}
    assert model_key(parse_scenario(same)) == model_key(parse_scenario(SMALL))


def test_agents_subscribe_only_to_their_own_topics(trained, model):
    _, out, _ = trained
    sc = parse_scenario(SMALL)
    seen = 0
    for phase in phases(sc):
        for name in phase_roles(phase, sc):
            if not name.startswith("agent/"):
                continue
            g = name.split("/")[1]
            role = build_role(name, sc, model, phase=phase, workdir=out)
            assert set(role.subscriptions) <= {"ctl/sync", "ctl/end", f"pmu/{g}", f"cmd/{g}", "fl/global"}, (phase, name)
            seen += 1
    assert seen == 27
