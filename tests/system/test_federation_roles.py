"""The federated roles as state machines: aggregator, FL client, learned policy (no processes)."""

import numpy as np
import pytest
import torch

from fedgrid.agents.chebykan import ChebyKAN
from fedgrid.agents.features import LocalData
from fedgrid.agents.policy import LearnedPolicy, ModelSpec, initial_params, load_model
from fedgrid.agents.roles.fl_client import FLClientRole
from fedgrid.agents.training import get_params
from fedgrid.plant.network import load_ieee39
from fedgrid.server.roles.model_server import ModelServer
from fedgrid.server.roles.round_runner import RoundRunner
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.shells.delivery import Delivery

CLIENTS = ["G2", "G3", "G4"]


def scenario(**federation):
    return parse_scenario({"name": "fl", "grid": {"fault": "F2"}, "deployment": {"default": "nn"},
                           "training": {"horizon": 5.0, "hidden": [4], "degree": 3},
                           "federation": {"rounds": 3, "clients": CLIENTS, "min_participants": 2,
                                          "round_timeout_s": 10.0, **federation}})


def update(agg, gen, params, rnd=None, loss=0.1, n=100, src=None):
    body = {"gen": gen, "round": agg.rounds.current if rnd is None else rnd, "params": params,
            "n_samples": n, "loss": loss}
    return agg.on_message(f"fl/update/{gen}", Message("fl_update", src or f"agent/{gen}", 1, None, None, body), 0.0)


def params_like(agg, value):
    return {k: np.full_like(v, value) for k, v in agg.rounds.global_params.items()}


def test_policy_inference_equals_the_torch_network():
    spec = ModelSpec((4, 32, 16, 1), 4, True)
    params = initial_params(spec, seed=3)
    net = ChebyKAN(list(spec.widths), spec.degree).double()
    net.load_state_dict({k: torch.as_tensor(v) for k, v in params.items()})
    policy = LearnedPolicy(spec, params)
    s = spec.scaling
    rng = np.random.default_rng(0)
    for omega, dev, rocof, t in rng.normal(size=(20, 4)) * [3, 1, 20, 100]:
        x = torch.tensor([[omega / s.omega, dev / s.delta_dev, rocof / s.rocof, t / s.t]], dtype=torch.float64)
        with torch.no_grad():
            expected = net(x).item() * s.p_a
        assert policy.p_a_hat(omega, dev, rocof, t) == pytest.approx(expected, abs=1e-12)


def test_policy_rejects_parameters_of_another_architecture():
    spec = ModelSpec((4, 8, 1), 4, True)
    with pytest.raises(ValueError, match="shape"):
        LearnedPolicy(spec, initial_params(ModelSpec((4, 9, 1), 4, True), 0))
    bad = initial_params(spec, 0)
    bad["layers.0.coeffs"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        LearnedPolicy(spec, bad)


def test_a_round_closes_when_every_client_reported(tmp_path):
    agg = RoundRunner(scenario(), tmp_path)
    first = agg.start(0.0)
    assert first[0].kind == "fl_global" and first[0].body["round"] == 1 and first[0].body["done"] == 0
    assert update(agg, "G2", params_like(agg, 1.0)) == []
    assert update(agg, "G3", params_like(agg, 2.0)) == []
    out = update(agg, "G4", params_like(agg, 3.0))
    assert out[0].body["round"] == 2
    case = load_ieee39()
    h = {g: float(x) for g, x in zip(case.gen_names, case.inertia_s) if g in CLIENTS}
    expected = sum(h[g] * v for g, v in zip(CLIENTS, (1.0, 2.0, 3.0))) / sum(h.values())
    for v in out[0].body["params"].values():
        assert np.allclose(v, expected, rtol=0, atol=1e-15)
    assert (tmp_path / "checkpoint.npz").exists() and len((tmp_path / "fl_rounds.jsonl").read_text().splitlines()) == 1


def test_bad_updates_are_rejected_and_logged(tmp_path):
    agg = RoundRunner(scenario(), tmp_path)
    agg.start(0.0)
    good = params_like(agg, 1.0)
    name = next(iter(good))
    update(agg, "G2", {**good, name: np.zeros((1, 1, 1))})  # wrong shape
    update(agg, "G3", {**good, name: np.full_like(good[name], np.inf)})  # non-finite
    update(agg, "G4", good, rnd=7)  # stale / future round
    body = {"gen": "G3", "round": 1, "params": good, "n_samples": 100, "loss": 0.1}
    agg.on_message("fl/update/G2", Message("fl_update", "agent/G2", 1, None, None, body), 0.0)  # another's gen
    assert agg.rejected == 4 and agg.rounds.updates == {}
    delivery = Delivery(agg)  # someone else's topic: the delivery rules refuse it before the role sees it
    delivery.message("fl/update/G2", Message("fl_update", "agent/G3", 1, None, None, {**body, "gen": "G2"}), 0.0)
    assert delivery.rejects["wrong_src"] == 1 and agg.rejected == 4 and agg.rounds.updates == {}
    assert any("wrong shape" in n for n in agg.notes) and any("non-finite" in n for n in agg.notes)
    update(agg, "G2", good)
    update(agg, "G2", good)  # the same client again: dropped without a line
    assert list(agg.rounds.updates) == ["G2"] and agg.resent == 1


def test_round_timeout_closes_with_enough_and_waits_without(tmp_path):
    agg = RoundRunner(scenario(), tmp_path)
    agg.start(0.0)
    update(agg, "G2", params_like(agg, 1.0))
    again = agg.on_timer(10.0)  # one of at least two: the round stays open, the model goes out again
    assert agg.rounds.completed == 0 and again[0].body["round"] == 1 and agg.next_deadline() == 20.0
    update(agg, "G3", params_like(agg, 1.0))
    nxt = agg.on_timer(20.0)
    assert agg.rounds.completed == 1 and nxt[0].body["round"] == 2
    assert agg.rounds.history[0].participants == ["G2", "G3"]
    assert any("without G4" in n for n in agg.notes)


def test_the_last_round_writes_the_model_and_says_done(tmp_path):
    agg = RoundRunner(scenario(rounds=1), tmp_path)
    agg.start(0.0)
    for g in CLIENTS:
        out = update(agg, g, params_like(agg, 0.5))
    assert agg.done and out[0].body["done"] == 1
    spec, params, meta = load_model(tmp_path / "model.npz")
    assert meta["rounds"] == 1 and all(np.all(v == 0.5) for v in params.values())
    served = ModelServer(scenario(rounds=1), tmp_path).answer("fl/model")
    assert served[0].topic == "fl/model" and served[0].body["done"] == 1


def test_a_restart_needs_resume_and_continues_after_the_checkpoint(tmp_path):
    agg = RoundRunner(scenario(), tmp_path)
    agg.start(0.0)
    for g in CLIENTS:
        update(agg, g, params_like(agg, 1.0))
    with pytest.raises(ValueError, match="--resume"):
        RoundRunner(scenario(), tmp_path)
    again = RoundRunner(scenario(), tmp_path, resume=True)
    assert again.rounds.completed == 1 and again.start(0.0)[0].body["round"] == 2
    assert any("resumed from the checkpoint after round 1" in n for n in again.notes)
    update(again, "G2", params_like(again, 1.0), rnd=1)  # an update of the finished round, re-sent
    assert again.resent == 1 and again.rounds.updates == {}


def data(n=200, seed=0):
    rng = np.random.default_rng(seed)
    omega, dev, rocof, t = rng.normal(0, 1, n), rng.normal(0, 0.5, n), rng.normal(0, 5, n), np.arange(n) * 0.01
    return LocalData(omega, dev, rocof, t, 0.3 * omega - dev)


def global_msg(agg_params, rnd, done=0):
    return Message("fl_global", "aggregator", 1, None, None, {"round": rnd, "params": agg_params, "done": done})


def test_a_client_trains_once_per_round_and_resends_its_update():
    sc = scenario()
    client = FLClientRole("G3", sc, data())
    assert client.start(0.0)[0].kind == "get"
    g = initial_params(ModelSpec.from_training(sc.training), 0)
    first = client.on_message("fl/model", global_msg(g, 1), 0.0)
    assert first[0].topic == "fl/update/G3" and first[0].body["round"] == 1 and client.next_deadline() is None
    again = client.on_message("fl/global", global_msg(g, 1), 0.0)
    assert again == first  # the same update, not a second training
    other = FLClientRole("G3", sc, data())
    assert np.array_equal(other.on_message("fl/global", global_msg(g, 1), 0.0)[0].body["params"]["layers.0.coeffs"],
                          first[0].body["params"]["layers.0.coeffs"])  # deterministic for seed, gen, round
    assert client.on_message("fl/global", global_msg(g, 1, done=1), 0.0) == [] and client.done


def test_a_client_ignores_a_model_of_another_architecture():
    client = FLClientRole("G3", scenario(), data())
    wrong = get_params(ChebyKAN([4, 5, 1], 3))
    assert client.on_message("fl/global", global_msg(wrong, 1), 0.0) == [] and client.rejected == 1


def pmu(gen, k, omega=0.1, delta=0.2):
    return Message("pmu", "plant", k, k, k * 0.01, {"gen": gen, "delta": delta, "omega": omega, "topo": 0})


def test_a_cpfl_agent_falls_back_to_its_learned_model_without_the_center():
    from fedgrid.agents.roles.agent import AgentRole
    from fedgrid.plant.laws import feedback_linearizing

    sc = parse_scenario({"name": "fb", "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"},
                         "training": {"hidden": [4], "degree": 3}})
    assert sc.runtime.fallback == "nn"
    agent = AgentRole("G5", sc)
    assert agent.start(0.0)[0].kind == "get"
    assert agent.on_message("ctl/sync", Message("sync", "plant", 1, None, None, {}), 0.0) == []  # no model: not ready
    params = initial_params(ModelSpec.from_training(sc.training), 0)
    agent.on_message("fl/model", global_msg(params, 20, done=1), 0.0)
    assert agent.on_message("ctl/sync", Message("sync", "plant", 2, None, None, {}), 0.0)[0].kind == "ready"
    for k in range(0, 76):
        agent.on_message("pmu/G5", pmu("G5", k), 0.0)
        agent.on_message("cmd/G5", Message("cmd", "center", k, k, k * 0.01, {"gen": "G5", "p_u": 0.5, "p_a": 0.0,
                                                                             "stale": 0}), 0.0)
    agent.on_peer("center", False, 1.0)
    act = agent.on_message("pmu/G5", pmu("G5", 76, omega=0.3, delta=0.25), 1.0)[0]
    policy = LearnedPolicy(ModelSpec.from_training(sc.training), params)
    rocof = (0.3 - 0.1) / 0.01
    expected = feedback_linearizing(policy.p_a_hat(0.3, 0.05, rocof, 0.76), 0.3, 0.05, 0.5, 0.005)
    assert act.body["source"] == "nn" and act.body["p_u"] == pytest.approx(expected, abs=1e-12)


def upd(agg, gen, now, value=1.0):
    body = {"gen": gen, "round": agg.rounds.current, "params": params_like(agg, value), "n_samples": 100, "loss": 0.1}
    return agg.on_message(f"fl/update/{gen}", Message("fl_update", f"agent/{gen}", 1, None, None, body), now)


def kinds(agg):
    return [(e["kind"], e["client"]) for e in agg.events]


def test_a_client_that_never_joined_is_waited_for_only_during_the_join_window(tmp_path):
    agg = RoundRunner(scenario(round_timeout_s=60.0), tmp_path)  # join window: start_timeout_s, 30 s
    agg.start(0.0)
    for g in ("G2", "G3"):
        agg.on_peer(f"agent/{g}", True, 0.5)
    assert upd(agg, "G2", 1.0) == [] and upd(agg, "G3", 1.2) == []  # G4 may still be starting
    assert agg.next_deadline() == 30.0
    out = agg.on_timer(30.0)  # the window closes: G4 is absent, round 1 closes at once
    assert out and out[0].body["round"] == 2
    assert kinds(agg) == [("client_lost", "G4")] and "has not joined within 30 s" in agg.events[0]["what"]
    upd(agg, "G2", 31.0)
    assert upd(agg, "G3", 31.5)[0].body["round"] == 3  # round 2 does not wait for G4 at all
    assert agg.rounds.history[1].participants == ["G2", "G3"]


def test_a_client_gone_mid_round_is_not_waited_for_and_rejoins_when_back(tmp_path):
    agg = RoundRunner(scenario(), tmp_path)
    agg.start(0.0)
    for g in CLIENTS:
        agg.on_peer(f"agent/{g}", True, 0.1)
    upd(agg, "G2", 1.0)
    upd(agg, "G3", 1.1)
    out = agg.on_peer("agent/G4", False, 2.0)  # its liveliness is gone: round 1 closes now, not at 10 s
    assert out and out[0].body["round"] == 2 and agg.rounds.history[0].participants == ["G2", "G3"]
    assert agg.on_peer("agent/G4", True, 3.0) == []  # back (restarted): round 2 waits for it again
    assert kinds(agg) == [("client_lost", "G4"), ("client_back", "G4")]
    upd(agg, "G2", 3.5)
    assert upd(agg, "G3", 3.6) == []
    assert upd(agg, "G4", 4.0)[0].body["round"] == 3
    assert agg.rounds.history[1].participants == CLIENTS


def test_a_client_that_timed_out_is_not_waited_for_until_it_answers(tmp_path):
    agg = RoundRunner(scenario(), tmp_path)
    agg.start(0.0)
    for g in CLIENTS:
        agg.on_peer(f"agent/{g}", True, 0.1)
    upd(agg, "G2", 1.0)
    upd(agg, "G3", 1.0)
    out = agg.on_timer(10.0)  # G4 is there (liveliness) but silent: the round closes at its timeout
    assert out[0].body["round"] == 2 and kinds(agg) == [("client_lost", "G4")]
    upd(agg, "G2", 11.0)
    assert upd(agg, "G3", 11.0)[0].body["round"] == 3  # round 2 closes without waiting 10 s for G4
    upd(agg, "G4", 12.0)  # a late answer (round 3 now): it is back and waited for again
    assert kinds(agg)[-1] == ("client_back", "G4")
    upd(agg, "G2", 12.5)
    assert upd(agg, "G3", 12.6) is not None and agg.rounds.done
    assert agg.rounds.history[2].participants == CLIENTS


def test_min_participants_still_holds_when_clients_are_gone(tmp_path):
    agg = RoundRunner(scenario(), tmp_path)  # min_participants 2
    agg.start(0.0)
    for g in CLIENTS:
        agg.on_peer(f"agent/{g}", True, 0.1)
    agg.on_peer("agent/G3", False, 0.5)
    agg.on_peer("agent/G4", False, 0.6)
    assert upd(agg, "G2", 1.0) == []  # alone: one update is not enough to close
    again = agg.on_timer(10.0)
    assert again and again[0].body["round"] == 1 and agg.waits == 1  # waits another timeout
    assert agg.on_peer("agent/G3", True, 11.0) == []
    assert upd(agg, "G3", 12.0)[0].body["round"] == 2


def test_a_client_asks_for_the_model_again_when_the_aggregator_comes_back(tmp_path):
    sc = scenario()
    data = LocalData(*(np.linspace(0, 1, 50) for _ in range(5)))
    client = FLClientRole("G2", sc, data)
    client.start(0.0)
    assert client.on_peer("aggregator", True, 0.1) == []  # the first sighting: it asked already
    assert client.on_peer("aggregator", False, 5.0) == []
    again = client.on_peer("aggregator", True, 6.0)
    assert [o.topic for o in again] == ["fl/model"]
