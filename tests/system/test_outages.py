"""Scripted outages and link faults under `testbed up`: real processes, real signals, real Zenoh.

The suite's shared small model (conftest's ``small_model``) is put in the model cache next to
the run directories; every run here finds it and executes only.
"""


import numpy as np
import pytest

from fedgrid.testbed.contracts.rundir import read_run_dir
from tests.support import pid_alive, processes, run_cli, shipped, short_training, write_scenario

SRC = {"none": 0, "dpfl": 1, "cpfl": 2, "nn": 3, "missing": 4}
DT = 0.01


def centralized_with_nn_fallback(name: str, **extra) -> dict:
    """F2 under CPFL with the learned model (the suite's shared small one) as every agent's fallback."""
    plant = {"horizon": 16.0, **extra.pop("plant", {})}
    return short_training(name, plant={**shipped("f2_full_decentral").get("plant", {}), **plant},
                          deployment={"default": "cpfl"}, runtime={"fallback": "nn"}, **extra)


@pytest.fixture(scope="module")
def runs(tmp_path_factory, small_model):
    """Where the runs go: the shared model is in their cache, so they execute only."""
    return small_model.seed_cache(tmp_path_factory.mktemp("outages"))


def up(tmp, name, timeout=600, **extra):
    f = write_scenario(tmp / f"{name}.yaml", centralized_with_nn_fallback(name, **extra))
    r = run_cli("up", str(f), "--out", str(tmp / name), timeout=timeout)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    assert "global model from the cache" in r.stdout
    return f, tmp / name, r.stdout


def spans(col, code):
    """The steps where a source column equals ``code``."""
    return set(np.flatnonzero(col == code).tolist())


def test_center_outage_agents_fall_back_to_their_model_and_return_to_cpfl(runs):
    outages = [{"process": "center", "action": "kill", "at": 3.0, "back_at": 6.0},
               {"process": "agent/G9", "action": "kill", "at": 4.0, "back_after_s": 0.5}]
    _, out, stdout = up(runs, "center_out", outages=outages, plant={"horizon": 20.0})
    run = read_run_dir(out)
    src = run.trajectory["source"]
    assert run.trajectory["t"][-1] == 20.0  # the plant kept stepping to the horizon
    ev = run.events
    assert [e["process"] for e in ev if e["kind"] == "process_killed"] == ["center", "agent/G9"]
    assert sorted(e["process"] for e in ev if e["kind"] == "process_restarted") == ["agent/G9", "center"]
    killed = next(e for e in ev if e["kind"] == "process_killed" and e["process"] == "center")
    lost = next(e for e in ev if e["kind"] == "peer_lost" and e["peer"] == "center")
    back = next(e for e in ev if e["kind"] == "peer_back" and e["peer"] == "center")
    assert 3.0 <= killed["t"] <= lost["t"] < 3.5 and back["t"] > 6.0
    others = [i for i in range(1, 10) if i != 8]  # G9 has its own outage
    for i in others:
        # CPFL before, the learned model from the plant seeing the center gone until it is back
        assert np.all(src[100:300, i] == SRC["cpfl"]), f"G{i + 1}"
        assert np.all(src[lost["step"] + 1:back["step"], i] == SRC["nn"]), f"G{i + 1}"
        assert np.all(src[back["step"] + 1:, i] == SRC["cpfl"]), f"G{i + 1}"  # the restarted center's commands again
    assert np.all(src[lost["step"] + 1:back["step"], 0] == SRC["dpfl"])  # G1 has no model: DPFL
    assert np.all(src[back["step"] + 1:, 0] == SRC["cpfl"]) and back["step"] < 1900  # CPFL again for 1 s at least
    # G9: crashed at 4 s (nothing from it), restarted, fetched the model, controls again
    g9_lost = next(e for e in ev if e["kind"] == "peer_lost" and e["peer"] == "agent/G9")
    g9_back = next(e for e in ev if e["kind"] == "peer_back" and e["peer"] == "agent/G9")
    assert np.all(src[g9_lost["step"] + 1:g9_back["step"], 8] == SRC["missing"])
    assert np.all(src[max(g9_back["step"], back["step"]) + 1:, 8] == SRC["cpfl"])
    m = run.metrics
    assert m["control_steps"]["G5"]["nn"] >= back["step"] - lost["step"] - 1
    assert [o["kind"] for o in m["communication"]["outages"]].count("process_killed") == 2
    assert "center killed (SIGKILL)" in stdout
    info = processes(out)
    assert all(not pid_alive(pid) for pid in info["pids"].values())


NETWORK = [{"kind": "link_down", "link": "G6<->center", "window": [1.0, 6.0]},
           {"kind": "link_down", "link": "G7<->center", "window": [1.0, 6.0]},
           {"kind": "loss", "link": "center->*", "p": 0.1, "window": [0.0, 16.0]},
           {"kind": "jitter", "link": "*->center", "steps": 2},
           {"kind": "duplicate", "link": "center->G2", "p": 0.3},
           {"kind": "actuator_loss", "gen": "G5", "p": 0.05}]


def test_link_faults_give_the_same_run_under_up_and_run(runs):
    f, out, _ = up(runs, "links", network=NETWORK)
    r = run_cli("run", str(f), "--out", str(runs / "links_run"), timeout=600)
    assert r.returncode == 0, r.stderr
    a, b = read_run_dir(out), read_run_dir(runs / "links_run")
    for key in ("delta", "omega", "p_u"):
        assert np.max(np.abs(a.trajectory[key] - b.trajectory[key])) <= 1e-9, key
    assert np.array_equal(a.trajectory["source"], b.trajectory["source"])
    # G6, G7 on their models while their links are down
    src = a.trajectory["source"]
    for i in (5, 6):
        assert np.all(src[100:600, i] == SRC["nn"])
    la, lb = a.metrics["communication"]["links"], b.metrics["communication"]["links"]
    assert la == lb  # the same messages sent, delivered, dropped, late and duplicated
    # commands counted from activation on, at every receiver alike (the plant's G1, the agents)
    assert {row["cmd"]["sent"] for link, row in la.items() if link.startswith("center->")} == {1601 - 75}
    assert la["center->G6"]["cmd"]["dropped"] >= 500 and la["G6->center"]["pmu"]["dropped"] == 500
    assert la["center->G2"]["cmd"]["duplicated"] > 0 and la["G5->plant"]["act"]["dropped"] > 0
    assert a.metrics["communication"]["fallbacks"] == b.metrics["communication"]["fallbacks"]


def test_a_paused_agent_is_a_hung_host_the_plant_steps_on_and_takes_it_back(runs):
    outages = [{"process": "agent/G5", "action": "pause", "at": 2.0, "back_after_s": 2.0}]
    _, out, stdout = up(runs, "pause", outages=outages, plant={"horizon": 15.0})
    run = read_run_dir(out)
    src = run.trajectory["source"][:, 4]
    assert run.trajectory["t"][-1] == 15.0
    assert [e["kind"] for e in run.events if e["kind"].startswith("process_")] == ["process_paused", "process_resumed"]
    paused = next(e for e in run.events if e["kind"] == "process_paused")
    k = paused["step"]
    assert SRC["missing"] in src[k:k + 400]  # no set-point from the hung agent
    back = next(e for e in run.events if e["kind"] in ("peer_back", "process_resumed") and e["step"] > k)
    assert np.all(src[back["step"] + 50:] == SRC["cpfl"])  # and it controls again once it runs
    assert "agent/G5 paused (SIGSTOP)" in stdout
