"""Emulated link faults through the roles (in-process shell): each kind changes delivery
exactly as specified, counted message by message and step by step, and the same seed gives
the same run."""

import numpy as np
import pytest

from fedgrid.testbed.contracts.netem import LinkEmulator
from fedgrid.testbed.contracts.protocol import Role
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.shells.inprocess import InProcessShell
from fedgrid.testbed.shells.phase_roles import build_role, phase_roles

DT = 0.01
G3, G4, G5, G6 = 2, 3, 4, 5  # column of each generator
SRC = {"none": 0, "dpfl": 1, "cpfl": 2, "nn": 3, "missing": 4}


class Recorder(Role):
    """Sees every message published on its topics, as published (before the receiver's link)."""

    name = "recorder"

    def __init__(self, patterns):
        super().__init__()
        self.subscriptions = tuple(patterns)
        self.seen: list[tuple[str, int, dict]] = []

    def on_message(self, topic, msg, now):
        self.seen.append((topic, msg.step, msg.body))
        return []

    def on(self, topic):
        return [(step, body) for t, step, body in self.seen if t == topic]


def run_with(network, model, horizon=3.0, seed=3):
    sc = parse_scenario({"name": "links", "seed": seed, "plant": {"horizon": horizon}, "grid": {"fault": "F2"},
                         "network": network})
    roles = [build_role(n, sc, model) for n in phase_roles("execute", sc)]
    rec = Recorder(("pdc", "cmd/*", "pmu/*", "act/*"))
    InProcessShell(roles + [rec]).run(roles[0])
    return sc, {r.name: r for r in roles}, rec


def fates(sc, src, dst, kind, steps):
    em = LinkEmulator(list(sc.network), sc.seed)
    return {k: em.deliveries(src, dst, kind, k, k * DT) for k in steps}


@pytest.fixture(scope="module")
def clean(model):
    return run_with([], model)


def test_link_down_cuts_both_directions_exactly_in_its_window(model, clean):
    sc, roles, rec = run_with([{"kind": "link_down", "link": "G6<->center", "window": [1.0, 2.0]}], model)
    k_act = 75
    window = set(range(100, 200))
    valid = {k: body["valid"][G6] for k, body in rec.on("pdc")}
    assert {k for k, v in valid.items() if v == 0} == window  # G6's PMU does not reach the center
    # the center keeps commanding G6 from its last value, and says how old it is
    stale = {k: body["stale"] for k, body in rec.on("cmd/G6")}
    assert all(stale[k] == k - 99 for k in window) and stale[99] == 0 and stale[200] == 0
    # G6 does not get those commands: dpfl (the fallback) exactly in the window, at once
    src = roles["plant"].trajectory.source[:, G6]
    assert {k for k in range(k_act, 301) if src[k] == SRC["dpfl"]} == window
    assert all(src[k] == SRC["cpfl"] for k in range(k_act, 301) if k not in window)
    assert roles["agent/G6"].stats()["link:center->G6:cmd:dropped"] == 100
    assert roles["plant"].stats()["link:G6->center:pmu:dropped"] == 100
    assert roles["plant"].intake.missing_actions == 0 and roles["plant"].intake.late_actions == 0
    marks = [(e["kind"], e["step"]) for e in roles["plant"].events if e["kind"].startswith("link_")]
    assert marks == [("link_fault", 100), ("link_restored", 200)]
    # nobody else is touched
    other = roles["plant"].trajectory.source[k_act:, [G3, G4, G5]]
    assert np.all(other == SRC["cpfl"])


def test_loss_drops_exactly_the_messages_its_hash_picks(model):
    sc, roles, rec = run_with([{"kind": "loss", "link": "center->G4", "p": 0.3, "window": [1.0, 3.0]}], model)
    lost = {k for k, f in fates(sc, "center", "G4", "cmd", range(301)).items() if f == []}
    assert 40 < len(lost) < 80 and all(100 <= k < 300 for k in lost)
    src = roles["plant"].trajectory.source[:, G4]
    assert {k for k in range(75, 301) if src[k] == SRC["dpfl"]} == lost
    st = roles["agent/G4"].stats()
    # the ledger counts the commands from activation on (step 75), the ones the agent waits for
    assert st["link:center->G4:cmd:dropped"] == len(lost) and st["link:center->G4:cmd:sent"] == 301 - 75
    assert st["fallbacks"] == len(lost)


@pytest.mark.parametrize("kind,extra", [("latency", {"steps": 3}), ("jitter", {"steps": 4}), ("reorder", {"p": 0.5})])
def test_a_late_pmu_reaches_the_center_with_its_own_step_and_age(kind, extra, model, clean):
    sc, roles, rec = run_with([{"kind": kind, "link": "G3->center", **extra}], model)
    ref = clean[1]["plant"].trajectory.delta  # the trajectory cannot differ before the first late entry is used
    delay = {k: f[0] for k, f in fates(sc, "G3", "center", "pmu", range(301)).items()}
    if kind == "latency":
        assert set(delay.values()) == {3}
    elif kind == "jitter":
        assert set(delay.values()) == {0, 1, 2, 3, 4}
    else:
        assert set(delay.values()) == {0, 1} and 100 < sum(delay.values()) < 200
    delta = roles["plant"].trajectory.delta
    for k, body in rec.on("pdc"):
        d = delay[k]
        if d > k:
            assert body["valid"][G3] == 0, k
        else:
            assert body["valid"][G3] == 1 and body["age"][G3] == d, k
            assert body["delta"][G3] == delta[k - d, G3], k  # the measurement of step k - d
    st = roles["plant"].stats()
    assert st.get("link:G3->center:pmu:late", 0) == sum(1 for d in delay.values() if d)
    if kind == "latency":
        assert all(body["stale"] == 3 for k, body in rec.on("cmd/G3") if k >= 3)
    assert np.array_equal(ref[:1], delta[:1])


def test_duplicates_arrive_twice_and_the_second_copy_is_rejected(model, clean):
    sc, roles, rec = run_with([{"kind": "duplicate", "link": "center->G4", "p": 0.5}], model)
    dup = {k for k, f in fates(sc, "center", "G4", "cmd", range(301)).items() if f == [0, 0]}
    assert 100 < len(dup) < 200
    agent = roles["agent/G4"]
    assert agent.rejected == len(dup)  # every second copy, before activation too
    assert agent.stats()["link:center->G4:cmd:duplicated"] == len({k for k in dup if k >= 75})  # counted from activation
    for key in ("delta", "omega", "p_u", "source"):  # harmless: the same run as without
        assert np.array_equal(getattr(roles["plant"].trajectory, key), getattr(clean[1]["plant"].trajectory, key))


def test_pmu_loss_on_the_field_wiring_withholds_the_frame_and_the_action(model):
    sc, roles, rec = run_with([{"kind": "pmu_loss", "gen": "G5", "p": 0.4}], model)
    lost = {k for k, f in fates(sc, "plant", "G5", "pmu", range(301)).items() if f == []}
    got = {k for k, _ in rec.on("pmu/G5")}
    assert got == set(range(301)) - lost
    src = roles["plant"].trajectory.source[:, G5]
    assert {k for k in range(301) if src[k] == SRC["missing"]} == lost
    assert np.all(roles["plant"].trajectory.p_u[sorted(lost), G5] == 0.0)
    # a WAN wildcard never touches the field wiring
    assert not LinkEmulator(list(parse_scenario({"name": "w", "network": [{"kind": "link_down", "link": "*<->*", "window": [0, 9]}]}).network), 0).deliveries("plant", "G5", "pmu", 1, 0.01) == []


def test_actuator_loss_drops_set_points_that_were_sent(model):
    sc, roles, rec = run_with([{"kind": "actuator_loss", "gen": "G5", "p": 0.4, "window": [0.5, 3.0]}], model)
    lost = {k for k, f in fates(sc, "G5", "plant", "act", range(301)).items() if f == []}
    assert all(50 <= k < 300 for k in lost) and lost
    sent = {k for k, _ in rec.on("act/G5")}
    assert lost <= sent  # the agent did act: its set-point was lost on the way
    src = roles["plant"].trajectory.source[:, G5]
    assert {k for k in range(301) if src[k] == SRC["missing"]} == lost
    assert roles["plant"].stats()["link:G5->plant:act:dropped"] == len(lost)


def test_a_lost_g1_command_makes_g1_fall_back_at_once(model):
    sc, roles, rec = run_with([{"kind": "link_down", "link": "center->G1", "window": [1.0, 1.5]}], model)
    src = roles["plant"].trajectory.source[:, 0]
    assert {k for k in range(75, 301) if src[k] == SRC["dpfl"]} == set(range(100, 150))


def test_the_same_seed_gives_the_same_run_and_another_seed_another(model):
    net = [{"kind": "loss", "link": "center->*", "p": 0.2, "window": [0.8, 3.0]},
           {"kind": "jitter", "link": "*->center", "steps": 2}, {"kind": "actuator_loss", "gen": "G7", "p": 0.1}]
    a, b, c = (run_with(net, model, seed=s)[1] for s in (5, 5, 6))
    for key in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(getattr(a["plant"].trajectory, key), getattr(b["plant"].trajectory, key))
    assert {n: r.stats() for n, r in a.items()} == {n: r.stats() for n, r in b.items()}
    assert not np.array_equal(a["plant"].trajectory.source, c["plant"].trajectory.source)


def test_fl_rounds_take_exactly_the_clients_whose_model_and_update_get_through(tmp_path):
    import json

    from fedgrid.testbed.runs.pipeline import run_pipeline

    raw = {"name": "fl_links", "seed": 2, "plant": {"horizon": 2.0}, "grid": {"fault": "F2"},
           "deployment": {"default": "nn"},
           "training": {"horizon": 5.0, "hidden": [4], "degree": 3, "batch_size": 64},
           "federation": {"rounds": 4, "round_timeout_s": 30.0},
           "network": [{"kind": "loss", "link": "*->aggregator", "p": 0.25, "rounds": [1, 4]},
                       {"kind": "link_down", "link": "aggregator->G3", "rounds": [2, 3]}]}
    sc = parse_scenario(raw)
    result = run_pipeline(sc, tmp_path / "run", retrain=True)
    rows = [json.loads(line) for line in (tmp_path / "run" / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == [1, 2, 3, 4]
    em = LinkEmulator(list(sc.network), sc.seed)
    for r in rows:
        # a round closes at its first attempt unless fewer than min_participants can answer it;
        # then the model goes out again (attempt + 1), and whoever got through at any attempt counts
        took, attempt = set(), 0
        while True:
            reach = {g for g in sc.federation.clients if em.deliveries("aggregator", g, "fl_global", attempt, None, r["round"])
                     and em.deliveries(g, "aggregator", "fl_update", attempt, None, r["round"])}
            took |= reach
            if len(reach) >= sc.federation.min_participants:
                break
            attempt += 1
        assert set(r["participants"]) == took, r
        assert ("G3" in took) == (r["round"] not in (2, 3))
    partial = [r["round"] for r in rows if len(r["participants"]) < 9]
    assert result.stats["train/aggregator"]["partial_rounds"] == len(partial) > 0
