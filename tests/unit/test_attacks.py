"""Each attack of ``adversaries:`` changes what the attacker's own role sends, and nothing
else (the roles driven by hand, no process); a clean scenario's run is unchanged; the
section's parser under hypothesis."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fedgrid.agents import attacks
from fedgrid.agents.features import LocalData
from fedgrid.agents.roles.agent import AgentRole
from fedgrid.agents.roles.fl_client import FLClientRole
from fedgrid.agents.roles.training_lies import training_lies
from fedgrid.agents.training import local_update, round_seed
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.server.roles.center import CenterRole
from fedgrid.testbed.contracts.adversaries import ATTACKS, TRAINING
from fedgrid.testbed.contracts.scenario import ScenarioError, parse_scenario
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.shells.inprocess import run_in_process

CLIENTS = ["G2", "G3", "G4", "G5"]


def _training(adversaries):
    return parse_scenario({"name": "x", "training": {"hidden": [3], "degree": 2, "epochs": 1, "batch_size": 16},
                           "deployment": {"default": "nn"}, "federation": {"clients": CLIENTS, "rounds": 4},
                           "adversaries": adversaries})


def _data(i: int) -> LocalData:
    r = np.random.default_rng(i)
    n = 64
    return LocalData(r.normal(0, 0.1, n), r.normal(0, 0.1, n), r.normal(0, 0.1, n), np.linspace(1, 5, n),
                     r.normal(0, 0.5, n))


def _global(rnd: int, value: float = 0.1) -> Message:
    params = {"layers.0.coeffs": np.full((4, 3, 3), value), "layers.1.coeffs": np.full((3, 1, 3), value)}
    return Message("fl_global", "aggregator", 1, rnd, None, {"round": rnd, "params": params, "done": 0})


def _client(gen, adversaries):
    sc = _training(adversaries)
    data = {g: _data(i) for i, g in enumerate(CLIENTS)}
    return FLClientRole(gen, sc, data[gen], training_lies(gen, sc, data.__getitem__))


def _send(role, rnd, value=0.1):
    (out,) = role.handle("fl/global", _global(rnd, value), 0.0)
    return out.body


def _same(a, b):
    return all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("attack,extra", [("sign_flip", {}), ("scale", {"factor": -3.0}), ("zero", {}),
                                          ("free_ride", {}), ("gaussian", {"sigma": 0.5}), ("label_flip", {})])
def test_a_byzantine_clients_update_is_what_its_attack_makes_of_the_honest_one(attack, extra):
    honest = _send(_client("G3", []), 1)
    lied_role = _client("G3", [{"gen": "G3", "attack": attack, **extra}])
    lied = _send(lied_role, 1)
    start = _global(1).body["params"]
    assert {k: v for k, v in lied.items() if k != "params"} == {k: v for k, v in honest.items() if k != "params"} \
        or attack == "label_flip"  # nothing but the parameters changes (label_flip: the loss too, it trained on -y)
    h, p = honest["params"], lied["params"]
    for k in h:
        d = h[k] - start[k]
        if attack == "sign_flip":
            assert np.allclose(p[k], start[k] - d)
        elif attack == "scale":
            assert np.allclose(p[k], start[k] - 3.0 * d)
        elif attack == "zero":
            assert not p[k].any()
        elif attack == "free_ride":
            assert np.array_equal(p[k], start[k])
        elif attack == "gaussian":
            assert 0.3 < np.std(p[k] - h[k]) < 0.8
    if attack == "label_flip":  # it trained on the negated label: the update of -y, bit for bit
        x, y = lied_role.x, lied_role.y
        flipped = local_update(lied_role.spec, lied_role.settings, x, -y, start, round_seed(0, 2, 1))[0]
        assert _same(p, flipped) and not _same(p, h)
    assert lied_role.poisoned == 1
    again = _client("G3", [{"gen": "G3", "attack": attack, **extra}])
    assert _same(_send(again, 1)["params"], p)  # the same draws every time (seeded)


def test_an_attack_acts_only_in_its_rounds_and_stale_resends_an_old_round():
    role = _client("G3", [{"gen": "G3", "attack": "sign_flip", "rounds": [2, 3]}])
    clean = _client("G3", [])
    assert _same(_send(role, 1)["params"], _send(clean, 1)["params"])
    assert not _same(_send(role, 2)["params"], _send(clean, 2)["params"])
    stale = _client("G3", [{"gen": "G3", "attack": "stale", "lag": 1, "rounds": [2, 4]}])
    r1 = _send(stale, 1, 0.1)["params"]
    r2 = _send(stale, 2, 0.2)["params"]
    assert _same(r2, r1)  # round 2 sends round 1's update
    assert _same(r1, _send(_client("G3", []), 1, 0.1)["params"])


@pytest.mark.parametrize("attack", ["alie", "ipm"])
def test_colluders_send_what_their_shared_honest_updates_give(attack):
    adv = [{"gen": ["G2", "G4"], "attack": attack}]
    honest = {g: _send(_client(g, []), 1)["params"] for g in ("G2", "G4")}
    start = _global(1).body["params"]
    sent = {g: _send(_client(g, adv), 1)["params"] for g in ("G2", "G4")}
    assert _same(sent["G2"], sent["G4"])  # both send the same crafted update
    z = attacks.alie_z(4, 2)  # 4 clients, 2 colluders: s = 1, z = Phi^-1(3/4)
    assert z == pytest.approx(0.6744897501960817)
    for k in start:
        both = np.stack([honest["G2"][k], honest["G4"][k]])
        want = both.mean(0) - z * both.std(0) if attack == "alie" else start[k] - 0.5 * (both.mean(0) - start[k])
        assert np.allclose(sent["G2"][k], want)


def test_attacks_of_one_host_may_not_overlap_in_one_place():
    bias = {"gen": "G5", "attack": "bias", "window": [1.0, 2.5]}
    with pytest.raises(ScenarioError, match=r"adversaries\[1\]: expected one measurement attack per host"):
        _execution([bias, {**bias, "attack": "ramp", "window": [2.0, 2.9]}])
    both = _execution([bias, {**bias, "target": "pdc"}, {**bias, "window": [2.5, 3.0]}])
    assert [a.target for a in both.adversaries] == ["local_pmu", "pdc", "local_pmu"]


def test_alie_z_is_baruchs_quantile():
    assert attacks.alie_z(9, 2) == pytest.approx(0.4307272992954576)  # s = 3, Phi^-1(6/9)
    assert attacks.alie_z(50, 12) == pytest.approx(0.5828415072712162)  # n = 50, f = 12: s = 14, Phi^-1(36/50)


def _execution(adversaries, mode="dpfl"):
    return parse_scenario({"name": "e", "plant": {"horizon": 3.0}, "grid": {"fault": "F2"},
                           "deployment": {"default": mode}, "adversaries": adversaries})


def _pmu(k, delta=0.3, omega=0.02):
    return Message("pmu", "plant", k, k, k * 0.01, {"gen": "G5", "delta": delta, "omega": omega, "topo": 0})


def _actions(sc, frames):
    role = AgentRole("G5", sc)
    out = []
    for k, (d, w) in enumerate(frames):
        out += [o for o in role.on_message("pmu/G5", _pmu(k, d, w), 0.0) if o.kind == "act"]
    return role, out


FRAMES = [(0.3 + 0.001 * k, 0.02 * math.sin(k / 10)) for k in range(400)]  # 4 s of a swing, activation at 0.25 s


@pytest.mark.parametrize("attack,extra", [("invert", {}), ("saturate", {"value": 3.0}), ("random", {"value": 2.0}),
                                          ("flood", {"copies": 5})])
def test_a_compromised_agents_set_point_is_replaced_in_its_window_only(attack, extra):
    clean = _actions(_execution([]), FRAMES)[1]
    role, lied = _actions(_execution([{"gen": "G5", "attack": attack, "window": [1.0, 2.0], **extra}]), FRAMES)
    inside = [o for o in lied if 1.0 <= o.t < 2.0 and o.step == round(o.t / 0.01)]
    real = [o for o in lied if o.step == round(o.t / 0.01)]
    assert len(real) == len(clean)
    for a, b in zip(real, clean):
        if not 1.0 <= b.t < 2.0 - 1e-9:
            assert a == b  # outside the window, bit for bit
        elif attack == "invert":
            assert a.body["p_u"] == -b.body["p_u"]
        elif attack == "saturate":
            assert a.body["p_u"] == 3.0
        elif attack == "random":
            assert -2.0 <= a.body["p_u"] <= 2.0 and a.body["p_u"] != b.body["p_u"]
        else:
            assert a == b
        assert {k: v for k, v in a.body.items() if k != "p_u"} == {k: v for k, v in b.body.items() if k != "p_u"}
    if attack == "flood":  # beside each action of the window, 5 stale copies of it
        assert len(lied) == len(clean) + 5 * len(inside)
    assert role.lies == len(inside) == 100


@pytest.mark.parametrize("attack,extra", [("bias", {"value": 0.1}), ("ramp", {"rate": 0.2}), ("step", {"factor": 2.0}),
                                          ("noise", {"sigma": 0.05}), ("freeze", {}), ("delay", {"lag": 7}),
                                          ("replay", {"record": [0.5, 1.0]})])
def test_false_data_on_the_local_pmu_is_what_the_agent_acts_on(attack, extra):
    adv = {"gen": "G5", "attack": attack, "window": [1.0, 2.0], **extra}
    sc = _execution([adv])
    fdi = attacks.Measurements(sc.adversaries, 0, 4, 0.01)
    seen = [fdi.take(k, k * 0.01, d, w) for k, (d, w) in enumerate(FRAMES)]
    for k, ((d, w), (d2, w2)) in enumerate(zip(FRAMES, seen)):
        t = k * 0.01
        if not 1.0 <= t < 2.0 - 1e-9:
            assert (d2, w2) == (d, w)
            continue
        if attack == "bias":
            assert (d2, w2) == (d, w + 0.1)
        elif attack == "ramp":
            assert d2 == d and w2 == pytest.approx(w + 0.2 * (t - 1.0))
        elif attack == "step":
            assert (d2, w2) == (d, 2.0 * w)
        elif attack == "noise":
            assert d2 == d and w2 != w
        elif attack == "freeze":
            assert (d2, w2) == FRAMES[99]
        elif attack == "delay":
            assert (d2, w2) == FRAMES[k - 7]
        elif attack == "replay":
            assert (d2, w2) == FRAMES[50 + (k - 100) % 50]
    # the agent acts on what it takes in: its DPFL action from the false frame
    role, lied = _actions(sc, FRAMES)
    _, clean = _actions(_execution([]), FRAMES)
    changed = [a.t for a, b in zip(lied, clean) if a != b]
    assert changed and min(changed) >= 1.0 - 1e-9 and role.fdi.lied == 100


def test_false_data_on_the_pdc_feed_is_what_the_center_computes_from(model):
    sc = _execution([{"gen": "G5", "attack": "bias", "value": 0.5, "target": "pdc", "window": [1.0, 2.0]}], "cpfl")
    honest = CenterRole(_execution([], "cpfl"), model)
    lied = CenterRole(sc, model)
    n = len(sc.generators)
    for k in (50, 150):
        body = {"delta": model.machines.delta0.copy(), "omega": np.full(n, 0.01), "valid": np.ones(n, dtype=np.uint8),
                "age": np.zeros(n, dtype=np.int64), "topo": 0}
        msg = Message("pdc", "plant", k, k, k * 0.01, body)
        a, b = lied.on_message("pdc", msg, 0.0), honest.on_message("pdc", msg, 0.0)
        if k == 50:
            assert a == b
        else:
            assert lied.omega[4] == 0.51 and honest.omega[4] == 0.01 and a != b


def test_a_clean_scenarios_run_is_unchanged_by_the_section(model):
    raw = {"name": "c", "plant": {"horizon": 5.0}, "grid": {"fault": "F2"}}
    ref = run_scenario(parse_scenario(raw), model).trajectory
    clean = run_in_process(parse_scenario({**raw, "adversaries": []}), model).trajectory
    far = run_in_process(parse_scenario({**raw, "adversaries": [{"gen": "G5", "attack": "invert", "window": [4.9, 5.0]}]}),
                         model).trajectory
    for key in ("delta", "omega", "p_u"):
        assert np.array_equal(getattr(clean, key), getattr(ref, key))
        assert np.array_equal(getattr(far, key)[:490], getattr(ref, key)[:490])  # bit for bit before its window


KEYS = ("gen", "attack", "rounds", "window", "target", "signal", "record", "factor", "sigma", "z", "epsilon", "lag",
        "value", "rate", "copies", "junk")
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-5, 50), st.floats(allow_nan=True), st.text(max_size=6),
                   st.sampled_from(list(ATTACKS) + ["G3", "G10", "G1", "pdc", "local_pmu", "delta"]),
                   st.lists(st.one_of(st.integers(-2, 30), st.floats(-1, 30), st.sampled_from(["G2", "G5"])), max_size=3))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=6), max_size=3))
def test_the_adversaries_parser_takes_anything_and_answers_a_scenario_or_one_line_per_problem(entries):
    raw = {"name": "f", "training": {"faults": ["F1"]}, "adversaries": entries}
    try:
        sc = parse_scenario(raw)
    except ScenarioError as err:
        lines = str(err).splitlines()
        assert lines and all(line.startswith("scenario: ") for line in lines)
        return
    assert parse_scenario(sc.to_dict()).adversaries == sc.adversaries  # what the child processes read
    for a in sc.adversaries:
        assert (a.rounds is None) or a.stage == TRAINING
