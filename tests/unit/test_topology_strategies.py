"""The topology-aware strategies ``coupling`` and ``closeness`` (server/strategies/): their
weights against hand computations (the 3-machine case, a radial case), IIWFedAvg as their
special case, the renormalization over a round's participants, their parameters through the
scenario schema, and the aggregator building them from the scenario's case."""

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fedgrid.plant.coherency import electrical_closeness
from fedgrid.plant.network import load_case, load_ieee39
from fedgrid.server.roles.round_runner import RoundRunner
from fedgrid.server.strategies import (
    REGISTRY,
    ClientUpdate,
    ClosenessWeighted,
    Context,
    CouplingWeighted,
    IIWFedAvg,
    make_strategy,
)
from fedgrid.testbed.contracts.scenario import ScenarioError, parse_scenario
from tests.unit.test_coherency import K_HAND, write_radial
from tests.unit.test_generators import FAULT, write_case


def context(case, clients=None) -> Context:
    clients = tuple(clients or case.gen_names[1:])
    return Context(clients, {g: float(h) for g, h in zip(case.gen_names, case.inertia_s)}, case)


def updates(clients) -> list[ClientUpdate]:
    return [ClientUpdate(g, 1, {"w": np.full(2, float(i))}, 10, 0.0) for i, g in enumerate(clients)]


IEEE39_CLIENTS = tuple(f"G{i}" for i in range(2, 11))


@functools.cache
def ieee39_strategy() -> CouplingWeighted:
    """The defaults on IEEE 39 over G2..G10."""
    return make_strategy("coupling", context(load_ieee39()))


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    return load_case(write_case(tmp_path_factory.mktemp("three") / "case"))


def test_the_weights_of_the_3_machine_case_by_hand(three):
    """Clients G2, G3 (G1 is the reference). From K (test_coherency.K_HAND):
    s_2 = 2.101776 + 1.084113 = 3.185889, s_3 = 1.710054 + 1.127024 = 2.837078;
    defaults (a = 0, b = 1): w_2 = 3.185889 / 6.022967 = 0.528956, w_3 = 0.471044;
    a = 1, b = 1: H s = 6.4 * 3.185889 = 20.389690 and 3.01 * 2.837078 = 8.539605,
    w_2 = 20.389690 / 28.929295 = 0.704810; a = 0, b = -1: w_2 = (1/3.185889) / (1/3.185889 +
    1/2.837078) = 0.471044."""
    assert np.allclose(np.abs(np.array(K_HAND))[1, [0, 2]].sum(), 3.185889, atol=1e-6)
    ctx = context(three)
    assert ctx.clients == ("G2", "G3")
    w = make_strategy("coupling", ctx).weights(updates(ctx.clients))
    assert w == pytest.approx({"G2": 0.528956, "G3": 0.471044}, abs=2e-6)
    w = make_strategy("coupling", ctx, {"inertia_exponent": 1.0}).weights(updates(ctx.clients))
    assert w == pytest.approx({"G2": 0.704810, "G3": 0.295190}, abs=2e-6)
    w = make_strategy("coupling", ctx, {"coupling_exponent": -1.0}).weights(updates(ctx.clients))
    assert w == pytest.approx({"G2": 0.471044, "G3": 0.528956}, abs=2e-6)


def test_a_1_b_0_is_iiwfedavg_bit_for_bit():
    case = load_ieee39()
    ctx = context(case)
    ours = make_strategy("coupling", ctx, {"inertia_exponent": 1.0, "coupling_exponent": 0.0})
    paper = make_strategy("iiwfedavg", ctx)
    for subset in (ctx.clients, ("G3", "G6", "G9"), ("G10",)):
        assert ours.weights(updates(subset)) == paper.weights(updates(subset))
        a, _ = ours.aggregate(updates(subset))
        b, _ = paper.aggregate(updates(subset))
        assert all(np.array_equal(a[k], b[k]) for k in a)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.sampled_from(["G2", "G3", "G4", "G5", "G6", "G7", "G8", "G9", "G10"]), min_size=1, max_size=9,
                unique=True),
       st.floats(-3, 3), st.floats(-3, 3))
def test_weights_sum_to_one_and_renormalize_over_the_participants(subset, a, b):
    strategy = CouplingWeighted(ieee39_strategy().inertia_s, ieee39_strategy().strength, a, b)
    everyone = strategy.weights(updates(IEEE39_CLIENTS))
    some = strategy.weights(updates(subset))
    assert set(some) == set(subset) and sum(some.values()) == pytest.approx(1.0, abs=1e-12)
    assert all(v > 0 for v in some.values())
    total = sum(everyone[g] for g in subset)
    assert some == pytest.approx({g: everyone[g] / total for g in subset}, rel=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.sampled_from(IEEE39_CLIENTS), min_size=1, max_size=9, unique=True),
       st.floats(-2000, 2000), st.floats(-2000, 2000))
def test_any_finite_exponents_give_a_distribution(subset, a, b):
    w = CouplingWeighted(ieee39_strategy().inertia_s, ieee39_strategy().strength, a, b).weights(updates(subset))
    assert set(w) == set(subset) and all(0.0 <= v <= 1.0 for v in w.values())
    assert sum(w.values()) == pytest.approx(1.0, abs=1e-12)


def test_ieee39_coupling_weights_favour_the_strongly_tied_machines():
    """The defaults on IEEE 39: w_i = s_i / sum s over G2..G10, each s_i the row sum of |K|
    off the diagonal; the largest is G10 (bus 30, next to G1's bus 39 through buses 2 and 1),
    the smallest G5 (bus 34, at the end of the radial 19-20-34)."""
    strategy = ieee39_strategy()
    w = strategy.weights(updates(IEEE39_CLIENTS))
    assert max(w, key=w.get) == "G10" and min(w, key=w.get) == "G5"
    assert sum(w.values()) == pytest.approx(1.0, abs=1e-12)
    s = strategy.strength
    assert w == pytest.approx({g: s[g] / sum(s.values()) for g in IEEE39_CLIENTS}, rel=1e-12)


def test_huge_exponents_give_weights_in_log_space(three):
    """H_i^a overflows for a = 1000 (6.4^1000): the weights come from the logs,
    w_i = exp(l_i - max l) / sum, l_i = a ln H_i + b ln s_i. By hand, a = 1000, b = 1:
    l_2 - l_3 = 1000 ln(6.4 / 3.01) + ln(3.185889 / 2.837078) = 754.3..., so G2 takes it all;
    a = -1000: G3 all; a = 1e-300 behaves as a = 0 through the direct path."""
    ctx = context(three)
    for a, winner in ((1000.0, "G2"), (-1000.0, "G3")):
        s = make_strategy("coupling", ctx, {"inertia_exponent": a})
        assert s.direct is None
        w = s.weights(updates(ctx.clients))
        assert w[winner] == 1.0 and sum(w.values()) == 1.0
    # a = 400 overflows 6.4^a; b = -6.5 a nearly cancels it: l_2 - l_3 = 400 ln(6.4 / 3.01)
    # - 2600 ln(3.185889 / 2.837078) = 301.7 - 301.5, a weight that is neither 0 nor 1
    s = make_strategy("coupling", ctx, {"inertia_exponent": 400.0, "coupling_exponent": -2600.0})
    assert s.direct is None
    w = s.weights(updates(ctx.clients))
    h, k = s.inertia_s, s.strength
    gap = 400 * math.log(h["G2"] / h["G3"]) - 2600 * math.log(k["G2"] / k["G3"])
    assert w["G2"] == pytest.approx(1 / (1 + math.exp(-gap)), rel=1e-9) and 0.3 < w["G2"] < 0.7
    assert sum(w.values()) == pytest.approx(1.0, abs=1e-15)
    assert make_strategy("coupling", ctx, {"inertia_exponent": 1e-300}).direct is not None


def test_bad_contexts_and_parameters_are_one_line_errors(three):
    with pytest.raises(ValueError, match=r"needs the network case \(Context.case\)"):
        make_strategy("coupling", Context(("G2",), {"G2": 3.0}))
    with pytest.raises(ValueError, match="has no parameter a "):
        make_strategy("coupling", context(three), {"a": 1.0})
    with pytest.raises(ValueError, match="must be positive"):
        CouplingWeighted({"G2": 3.0}, {"G2": 0.0})
    base = {"name": "x", "training": {}, "federation": {"strategy": "coupling"}}
    for params, message in (({"coupling_exponent": float("nan")}, "federation.strategy_params.coupling_exponent: "
                                                                  "expected a number"),
                            ({"b": 1}, "federation.strategy_params.b: expected a parameter of CouplingWeighted"),
                            ({"inertia_exponent": "one"}, "federation.strategy_params.inertia_exponent: expected a number")):
        raw = {**base, "federation": {**base["federation"], "strategy_params": params}}
        with pytest.raises(ScenarioError) as e:
            parse_scenario(raw)
        assert message in str(e.value) and "\n" not in str(e.value).strip()
    parsed = parse_scenario({**base, "federation": {"strategy": "coupling", "strategy_params": {"inertia_exponent": 1}}})
    assert parsed.federation.strategy_params == {"inertia_exponent": 1.0}


def test_the_aggregator_builds_it_from_the_scenarios_case(tmp_path):
    case_dir = write_case(tmp_path / "three")
    sc = parse_scenario({"name": "three_fl", "grid": {"case": str(case_dir), "fault": FAULT},
                         "deployment": {"default": "nn"}, "training": {"fault": FAULT, "horizon": 5.0},
                         "federation": {"strategy": "coupling", "rounds": 2}})
    role = RoundRunner(sc, tmp_path / "work")
    assert isinstance(role.strategy, CouplingWeighted) and REGISTRY["coupling"] is CouplingWeighted
    assert role.strategy.weights(updates(("G2", "G3"))) == pytest.approx({"G2": 0.528956, "G3": 0.471044}, abs=2e-6)


def test_iiwfedavg_is_unchanged_by_the_new_strategy():
    """The registry's older entries and their order stay; a scenario without the new
    strategy resolves exactly as before."""
    assert list(REGISTRY)[:5] == ["iiwfedavg", "fedavg", "fedavg_samples", "coupling", "closeness"]  # then later ones
    assert REGISTRY["iiwfedavg"] is IIWFedAvg
    assert parse_scenario({"name": "x", "training": {}}).federation.strategy == "iiwfedavg"


# --- closeness -----------------------------------------------------------------------------------


def test_the_closeness_weights_of_a_radial_case_by_hand(tmp_path):
    """Clients G2, G3 of test_coherency's radial case: mean distance to the 4 buses G2
    (0.5 + 0.4 + 0.2 + 0.45) / 4 = 0.3875 pu, G3 (0.45 + 0.35 + 0.55 + 0.3) / 4 = 0.4125 pu;
    w_2 = (1/0.3875) / (1/0.3875 + 1/0.4125) = 0.4125 / 0.8 = 0.515625, w_3 = 0.484375;
    a = 1, b = 1: H c = 5 / 0.3875 = 12.903226 and 4 / 0.4125 = 9.696970, w_2 = 0.570934."""
    ctx = context(load_case(write_radial(tmp_path / "radial")))
    assert ctx.clients == ("G2", "G3")
    w = make_strategy("closeness", ctx).weights(updates(ctx.clients))
    assert w == pytest.approx({"G2": 0.515625, "G3": 0.484375}, rel=1e-12)
    w = make_strategy("closeness", ctx, {"inertia_exponent": 1.0}).weights(updates(ctx.clients))
    assert w == pytest.approx({"G2": 12.903226 / 22.600196, "G3": 9.696970 / 22.600196}, rel=1e-6)
    assert w["G2"] == pytest.approx(0.570934, abs=1e-6)
    assert make_strategy("closeness", ctx).weights(updates(("G3",))) == {"G3": 1.0}


def test_closeness_on_ieee39_sums_to_one_and_is_iiwfedavg_at_a_1_b_0():
    case = load_ieee39()
    ctx = context(case)
    w = make_strategy("closeness", ctx).weights(updates(IEEE39_CLIENTS))
    assert sum(w.values()) == pytest.approx(1.0, abs=1e-12) and max(w, key=w.get) == "G10" and min(w, key=w.get) == "G5"
    ours = make_strategy("closeness", ctx, {"inertia_exponent": 1.0, "closeness_exponent": 0.0})
    for subset in (IEEE39_CLIENTS, ("G4", "G7")):
        assert ours.weights(updates(subset)) == make_strategy("iiwfedavg", ctx).weights(updates(subset))
    with pytest.raises(ValueError, match=r"needs the network case"):
        make_strategy("closeness", Context(("G2",), {"G2": 3.0}))
    with pytest.raises(ValueError, match="has no parameter coupling_exponent"):
        make_strategy("closeness", ctx, {"coupling_exponent": 1.0})
    with pytest.raises(ValueError, match="closeness: inertia constants and c_i must be positive"):
        ClosenessWeighted({"G2": 3.0}, {"G2": -1.0})


def test_the_aggregator_builds_closeness_from_the_scenarios_case(tmp_path):
    case_dir = write_case(tmp_path / "three")
    sc = parse_scenario({"name": "three_fl", "grid": {"case": str(case_dir), "fault": FAULT},
                         "deployment": {"default": "nn"}, "training": {"fault": FAULT, "horizon": 5.0},
                         "federation": {"strategy": "closeness", "rounds": 1,
                                        "strategy_params": {"closeness_exponent": 2}}})
    role = RoundRunner(sc, tmp_path / "work")
    assert isinstance(role.strategy, ClosenessWeighted) and role.strategy.b == 2.0
    c = dict(zip(("G1", "G2", "G3"), electrical_closeness(load_case(case_dir))))
    total = c["G2"] ** 2 + c["G3"] ** 2
    assert role.strategy.weights(updates(("G2", "G3"))) == pytest.approx({g: c[g] ** 2 / total for g in ("G2", "G3")},
                                                                         rel=1e-12)
