"""The Byzantine-robust rules on hand-made updates with known answers, and their
preconditions as the scenario reader reports them."""

import numpy as np
import pytest

from fedgrid.agents.model_set import ModelSet
from fedgrid.server.strategies import REGISTRY, ClientUpdate, Context, make_strategy, robust
from fedgrid.testbed.contracts.scenario import ScenarioError, parse_scenario

CLIENTS = tuple(f"G{i}" for i in range(2, 11))
H = dict(zip(CLIENTS, (30.3, 35.8, 28.6, 26.0, 34.8, 26.4, 24.3, 34.5, 42.0)))


def ups(rows, clients=CLIENTS):
    """Updates whose model is one parameter ``w`` holding the row."""
    return [ClientUpdate(c, 1, {"w": np.asarray(r, dtype=float)}, 10, 0.1) for c, r in zip(clients, rows)]


def agg(name, updates, current=None, **params):
    s = make_strategy(name, Context(tuple(u.client for u in updates), H), params)
    start = ModelSet(current if current is not None else {k: np.zeros_like(v) for k, v in updates[0].params.items()})
    models, w = s.aggregate_models(updates, start)
    return models.params, w


def test_stack_and_unstack_are_inverse():
    m = {"a": np.arange(6.0).reshape(2, 3), "b": np.array([7.0])}
    X = robust.stack([m, m])
    assert X.shape == (2, 7)
    back = robust.unstack(X[0], m)
    assert all(np.array_equal(back[k], m[k]) for k in m)


def test_median_of_five_with_two_liars_is_the_honest_middle():
    rows = [[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [1e6, -1e6], [-1e6, 1e6]]
    p, w = agg("median", ups(rows, CLIENTS[:5]))
    assert np.array_equal(p["w"], [2.0, 20.0])
    assert w["G2"] == 0.0 and w["G5"] == 0.0 and w["G3"] == pytest.approx(1.0)  # G3's values are the middle ones


def test_median_of_an_even_count_is_the_mean_of_the_two_middle_values():
    p, _ = robust.coordinate_median(np.array([[1.0], [2.0], [4.0], [100.0]]))
    assert np.array_equal(p, [3.0])


def test_trimmed_mean_drops_the_extremes_per_coordinate():
    rows = [[1.0, 5.0], [2.0, 5.0], [3.0, 5.0], [4.0, 5.0], [100.0, -100.0]]
    p, w = agg("trimmed_mean", ups(rows, CLIENTS[:5]), beta=0.2)  # floor(0.2 * 5) = 1 each end
    assert np.allclose(p["w"], [3.0, 5.0])
    assert w["G6"] == 0.0  # the liar's values were trimmed in every coordinate
    with pytest.raises(ValueError, match="beta"):
        make_strategy("trimmed_mean", Context(CLIENTS, H), {"beta": 0.5})


def test_krum_picks_the_update_closest_to_its_neighbours():
    # n = 5, f = 1: each scores its n - f - 2 = 2 nearest; the cluster at 0 wins, its middle best
    rows = [[0.0, 0.0], [0.1, 0.0], [-0.1, 0.0], [0.0, 0.3], [50.0, 50.0]]
    p, w = agg("krum", ups(rows, CLIENTS[:5]), f=1)
    assert np.array_equal(p["w"], [0.0, 0.0])
    assert w == {"G2": 1.0, "G3": 0.0, "G4": 0.0, "G5": 0.0, "G6": 0.0}
    scores = robust.krum_scores(np.array(rows), 1)
    assert scores[0] == pytest.approx(0.01 + 0.01) and np.argmax(scores) == 4


def test_multikrum_averages_the_m_best_and_excludes_the_rest():
    rows = [[0.0, 0.0], [0.1, 0.0], [-0.1, 0.0], [0.0, 0.3], [50.0, 50.0]]
    p, w = agg("multikrum", ups(rows, CLIENTS[:5]), f=1, m=3)
    assert np.allclose(p["w"], [0.0, 0.0]) and {c for c, v in w.items() if v == 0} == {"G5", "G6"}
    p, w = agg("multikrum", ups(rows, CLIENTS[:5]), f=1)  # m = n - f = 4: only the far one out
    assert np.allclose(p["w"], [0.0, 0.075]) and {c for c, v in w.items() if v == 0} == {"G6"}


def test_krum_needs_more_than_2f_plus_2_clients():
    with pytest.raises(ValueError, match="n > 2f"):
        robust.krum_scores(np.zeros((4, 2)), 1)
    with pytest.raises(ValueError, match="Krum needs"):
        make_strategy("krum", Context(CLIENTS[:4], H), {"f": 1})
    with pytest.raises(ValueError, match="whole number"):
        make_strategy("krum", Context(CLIENTS, H), {"f": 1.5})


def test_bulyan_on_nine_with_one_liar():
    # n = 9, f = 1: theta = 7 chosen by Krum, beta = 5 values closest to their median averaged
    rows = [[float(v), 1.0] for v in (1, 2, 3, 4, 5, 6, 7, 8)] + [[1e3, -1e3]]
    vec, share, sel = robust.bulyan(np.array(rows), 1)
    assert 8 not in sel and len(sel) == 7
    assert share[8] == 0.0
    chosen = sorted(np.array(rows)[sel, 0])  # the 7 chosen first coordinates; the 5 closest to their median
    med = np.median(chosen)
    closest = sorted(chosen, key=lambda v: (abs(v - med), v))[:5]
    assert vec[0] == pytest.approx(np.mean(closest)) and vec[1] == 1.0


def test_bulyan_needs_4f_plus_3():
    make_strategy("bulyan", Context(CLIENTS, H), {"f": 1})
    with pytest.raises(ValueError, match="4f \\+ 3 = 11"):
        make_strategy("bulyan", Context(CLIENTS, H), {"f": 2})


def test_norm_clip_bounds_each_change():
    rows = [[1.0, 0.0], [0.0, 1.0], [30.0, 40.0]]  # change norms 1, 1, 50 from the zero model
    p, w = agg("norm_clip", ups(rows, CLIENTS[:3]), tau=1.0)
    assert np.allclose(p["w"], [(1 + 0 + 0.6) / 3, (0 + 1 + 0.8) / 3])
    assert w["G4"] == pytest.approx(0.02 / 2.02)
    p, _ = agg("norm_clip", ups(rows, CLIENTS[:3]))  # tau 0: the median norm, 1
    assert np.allclose(p["w"], [(1 + 0 + 0.6) / 3, (0 + 1 + 0.8) / 3])
    p, _ = agg("norm_clip", ups(rows, CLIENTS[:3]), current={"w": np.array([30.0, 40.0])},
               tau=100.0)  # nothing clipped: the plain mean
    assert np.allclose(p["w"], [31 / 3, 41 / 3])


def test_weighted_median_follows_the_inertia():
    X = np.array([[1.0], [2.0], [3.0]])
    assert robust.weighted_median(X, [1.0, 1.0, 1.0])[0][0] == 2.0
    assert robust.weighted_median(X, [1.0, 1.0, 5.0])[0][0] == 3.0  # the heavy one holds more than half
    assert robust.weighted_median(X, [1.0, 1.0, 2.0])[0][0] == 2.0  # exactly half reached at 2
    rows = [[0.0]] * 8 + [[1e6]]  # G10 (14.9 % of the inertia) lies: the weighted median ignores it
    p, w = agg("iiw_median", ups(rows))
    assert p["w"][0] == 0.0 and w["G10"] == 0.0


def test_iiw_multikrum_averages_the_selected_with_inertia_weights():
    rows = [[1.0]] * 4 + [[2.0]] * 4 + [[1e4]]
    p, w = agg("iiw_multikrum", ups(rows), f=1)
    assert w["G10"] == 0.0
    h = np.array([H[c] for c in CLIENTS[:8]])
    assert p["w"][0] == pytest.approx((h[:4].sum() * 1 + h[4:].sum() * 2) / h.sum())
    assert sum(w.values()) == pytest.approx(1.0)


def test_iiw_clip_keeps_the_weights_and_bounds_the_heavy_liar():
    rows = [[1.0]] * 8 + [[1e6]]
    p, w = agg("iiw_clip", ups(rows), tau=1.0)
    assert p["w"][0] == pytest.approx(1.0)  # every change clipped to 1: G10's is 1, like the others
    p, _ = agg("iiwfedavg", ups(rows))
    assert p["w"][0] > 1e5  # IIWFedAvg alone: G10's 14.9 % of 1e6


def test_a_robust_round_with_too_few_participants_falls_back_to_the_median():
    rows = [[1.0], [2.0], [100.0]]
    s = make_strategy("krum", Context(CLIENTS, H), {"f": 1})  # built for nine
    models, w = s.aggregate_models(ups(rows, CLIENTS[:3]), ModelSet({"w": np.zeros(1)}))
    assert models.params["w"][0] == 2.0


def test_every_robust_rule_is_in_the_registry_with_its_parameters():
    for name in ("median", "trimmed_mean", "krum", "multikrum", "bulyan", "norm_clip", "iiw_median", "iiw_multikrum",
                 "iiw_clip"):
        assert REGISTRY[name].summary


def test_the_scenario_reader_reports_a_precondition_in_one_line():
    raw = {"name": "b", "training": {"faults": ["F1"]}, "federation": {"strategy": "bulyan", "strategy_params": {"f": 2}}}
    with pytest.raises(ScenarioError) as err:
        parse_scenario(raw)
    assert "4f + 3" in str(err.value)
    raw["federation"]["strategy_params"] = {"f": 1}
    assert parse_scenario(raw).federation.strategy == "bulyan"
