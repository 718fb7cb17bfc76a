"""ESS ratings (plant/ess.py) applied by the plant, the ``ess`` scenario section, and the ESS and
synchronism metrics, against hand computations; without ratings every result is main's."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fedgrid.plant import ess, metrics
from fedgrid.plant.dynamics import rk4_step
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.plant.simulator import Plant
from fedgrid.testbed.contracts.rundir import TRAJECTORY_KEYS, read_trajectory, write_trajectory
from fedgrid.testbed.contracts.scenario import ScenarioError, load_scenario, parse_scenario
from fedgrid.testbed.runs.run_metrics import run_metrics
from fedgrid.testbed.shells.inprocess import run_in_process
from fedgrid.testbed.tools.experiment.summary import metric_value
from tests.support import SCENARIOS, shipped

INF = math.inf


def _apply(p, stored, energy, limit, dt=0.01):
    n = len(p)
    return ess.applied_power(np.array(p, float), np.full(n, stored), np.full(n, energy), np.full(n, limit), dt)


# --- the limits ------------------------------------------------------------------------------

def test_the_setpoint_saturates_at_the_power_limit_both_ways():
    out = _apply([3.0, -3.0, 1.5, -0.5, 0.0], stored=25.0, energy=50.0, limit=2.0)
    assert out.tolist() == [2.0, -2.0, 1.5, -0.5, 0.0]


def test_an_empty_store_delivers_nothing_but_can_charge():
    assert _apply([1.0, -1.0], stored=0.0, energy=50.0, limit=2.0).tolist() == [0.0, -1.0]


def test_a_full_store_absorbs_nothing_but_can_discharge():
    assert _apply([1.0, -1.0], stored=50.0, energy=50.0, limit=2.0).tolist() == [1.0, 0.0]


def test_a_nearly_empty_store_gives_what_it_holds_within_the_step():
    # 0.005 pu s over dt = 0.01 s: at most 0.5 pu, and then it is empty
    p = _apply([2.0], stored=0.005, energy=50.0, limit=2.0)
    assert p.tolist() == [0.5]
    assert ess.stored_energy_step(np.array([0.005]), p, np.array([50.0]), 0.01).tolist() == [0.0]


def test_no_rating_is_the_setpoint_itself():
    p = np.array([1e9, -3.25, 0.1, -0.0])
    assert np.array_equal(_apply(p, stored=0.0, energy=INF, limit=INF), p)


def test_the_stored_energy_integrates_the_applied_power_as_by_hand():
    """Capacity 1 pu s at SOC 0.5, limit 10 pu, dt 0.1 s, set-points 2, 2, 2, -3 pu:
    0.5 -> 0.3 -> 0.1 -> empty (the third step delivers only 0.1 / 0.1 = 1 pu) -> 0.3."""
    rating = ess.EssRatings(np.array([10.0]), np.array([1.0]), np.array([0.5]))
    stored, delivered, socs = rating.initial_stored(), [], []
    for p_set in (2.0, 2.0, 2.0, -3.0):
        socs.append(float(ess.state_of_charge(stored, rating.energy)[0]))
        p = ess.applied_power(np.array([p_set]), stored, rating.energy, rating.power_limit, 0.1)
        delivered.append(float(p[0]))
        stored = ess.stored_energy_step(stored, p, rating.energy, 0.1)
    socs.append(float(ess.state_of_charge(stored, rating.energy)[0]))
    assert delivered == pytest.approx([2.0, 2.0, 1.0, -3.0], abs=1e-12)
    assert socs == pytest.approx([0.5, 0.3, 0.1, 0.0, 0.3], abs=1e-12)


def test_an_unlimited_store_has_no_state_of_charge():
    rating = ess.EssRatings(np.array([2.0]), np.array([INF]), np.array([0.5]))
    assert rating.initial_stored().tolist() == [0.0]
    assert math.isnan(ess.state_of_charge(rating.initial_stored(), rating.energy)[0])


finite_or_inf = st.one_of(st.floats(1e-3, 1e3), st.just(INF))


@settings(max_examples=300, deadline=None)
@given(p=st.floats(-1e6, 1e6), frac=st.floats(0.0, 1.0), energy=finite_or_inf,
       limit=st.one_of(st.floats(0.0, 1e3), st.just(INF)), dt=st.floats(1e-3, 1.0))
def test_the_applied_power_never_exceeds_the_setpoint_the_rating_or_the_store(p, frac, energy, limit, dt):
    stored = np.array([frac * energy if math.isfinite(energy) else 0.0])
    cap, lim = np.array([energy]), np.array([limit])
    out = ess.applied_power(np.array([p]), stored, cap, lim, dt)[0]
    assert abs(out) <= abs(p) and abs(out) <= limit and out * p >= 0.0  # never more, never the other way
    after = ess.stored_energy_step(stored, np.array([out]), cap, dt)[0]
    if math.isfinite(energy):
        assert 0.0 <= after <= energy
        assert out <= stored[0] / dt * (1 + 1e-12) and -out <= (energy - stored[0]) / dt * (1 + 1e-12)
    else:
        assert after == 0.0


# --- the plant -------------------------------------------------------------------------------

def test_the_plant_integrates_the_applied_power_not_the_setpoint(model):
    sc = parse_scenario({"name": "e", "ess": {"power_limit_pu": 1.0, "energy_pu_s": 0.02, "soc0": 0.25}})
    plant = Plant(model, 0.01, sc.machine_damping, [], sc.ess_ratings)
    p_set = np.linspace(-3.0, 3.0, 10)
    # 0.005 pu s stored: at most 0.5 pu out; 0.015 pu s of room: at most 1 pu (the limit) in
    expected = np.clip(p_set, -1.0, 0.5)
    assert np.array_equal(plant.applied(p_set), expected)
    delta, omega = rk4_step(plant.delta, plant.omega, expected, plant.c_mat, plant.s_mat, plant.p_mech,
                            plant.damping, plant.inv_m, 0.01)
    plant.step(p_set)
    assert np.array_equal(plant.delta, delta) and np.array_equal(plant.omega, omega)
    assert plant.soc == pytest.approx((0.005 - expected * 0.01) / 0.02, abs=1e-12)


RATED = {"power_limit_pu": 1.0, "energy_pu_s": 2.0, "soc0": 0.5, "G1": {"power_limit_pu": None, "energy_pu_s": None},
         "G9": {"power_limit_pu": 0.5}}


def _rated_f2(horizon=5.0):
    raw = shipped("f2_cpfl")
    raw["plant"] = {**raw.get("plant", {}), "horizon": horizon, "metrics_window": horizon}
    raw["ess"] = RATED
    return parse_scenario(raw)


def test_the_roles_apply_the_ratings_as_the_reference_loop_does(model):
    """``testbed run`` and ``up`` drive PlantRole; the reference loop is the physics reference."""
    sc = _rated_f2()
    plant = run_in_process(sc, model).trajectory
    ref = run_scenario(sc, model).trajectory
    for key in ("delta", "omega", "p_u", "source", "p_ess", "soc"):
        assert np.array_equal(getattr(plant, key), getattr(ref, key), equal_nan=True), key
    limit = np.array([INF] + [1.0] * 7 + [0.5, 1.0])
    assert np.all(np.abs(ref.p_ess) <= limit)
    assert np.any(np.abs(ref.p_u) > limit)  # the CPFL set-points ask for more: the rating bites
    assert np.array_equal(ref.p_ess[:, 0], ref.p_u[:, 0]) and np.all(np.isnan(ref.soc[:, 0]))  # G1 unlimited
    soc = ref.soc[:, 1:]
    assert np.all((soc >= 0.0) & (soc <= 1.0)) and np.all(soc[0] == 0.5) and np.any(soc[-1] != 0.5)


def test_the_trajectory_file_carries_the_ess_arrays_only_with_ratings(model, tmp_path):
    rated = run_scenario(_rated_f2(1.0), model).trajectory
    plain = run_scenario(parse_scenario({"name": "p", "plant": {"horizon": 1.0}, "grid": {"fault": "F2"}}),
                         model).trajectory
    for name, tr, keys in (("rated", rated, {*TRAJECTORY_KEYS, "p_ess", "soc"}), ("plain", plain, set(TRAJECTORY_KEYS))):
        (tmp_path / name).mkdir()
        write_trajectory(tmp_path / name, tr)
        assert set(read_trajectory(tmp_path / name)) == keys, name


# --- without ratings: main's results ---------------------------------------------------------

# The metrics' keys before the ESS ratings existed (main at 002ba89), in their order. That
# the F2 CPFL trajectory and a whole IIWFedAvg pipeline stay bit for bit main's without an
# ``ess`` section was measured (docs/results.md, "ESS ratings"); stored hashes of a whole
# pipeline, the same on every CPU, are in tests/system/test_portable_bits.py.
MAIN_KEYS = ("generators", "average_stability_time_s", "stabilized", "max_angle_spread_rad", "synchronous",
             "weight_zones_percent", "activation_time_s", "window_s", "units")
MAIN_GENERATOR_KEYS = ("nadir", "stability_time_s", "df_percent", "hops", "pole_slips")


def test_without_ratings_the_trajectory_has_no_ess_arrays_and_the_old_keys_keep_their_order(model):
    sc = load_scenario(SCENARIOS / "f2_cpfl.yaml")
    assert sc.ess is None and "ess" not in sc.to_dict()
    tr = run_scenario(sc, model).trajectory
    assert tr.p_ess is None and tr.soc is None
    m = run_metrics(tr.t, tr.delta, tr.omega, tr.p_u, sc, model.case)
    assert list(m)[:len(MAIN_KEYS)] == list(MAIN_KEYS)  # the new keys come after, the old ones keep their order
    for row in m["generators"].values():
        assert list(row)[:len(MAIN_GENERATOR_KEYS)] == list(MAIN_GENERATOR_KEYS)
    assert m["ess_rated"] is False and m["ess_peak_pu"] > 0.0


def test_an_unlimited_rating_changes_nothing(model):
    raw = {"name": "u", "plant": {"horizon": 20.0}, "grid": {"fault": "F2"}, "ess": {}}
    rated, plain = (run_scenario(parse_scenario(r), model).trajectory for r in (raw, {**raw, "ess": None}))
    for key in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(getattr(rated, key), getattr(plain, key)), key
    assert np.array_equal(rated.p_ess, plain.p_u) and np.all(np.isnan(rated.soc))


# --- the scenario section --------------------------------------------------------------------

def test_the_ess_section_resolves_per_generator_and_round_trips():
    sc = _rated_f2()
    r = sc.ess_ratings
    assert r.power_limit.tolist() == [INF] + [1.0] * 7 + [0.5, 1.0]
    assert r.energy.tolist() == [INF] + [2.0] * 9 and r.soc0.tolist() == [0.5] * 10
    assert sc.to_dict()["ess"]["G9"] == {"power_limit_pu": 0.5}
    assert parse_scenario(sc.to_dict()) == sc


@pytest.mark.parametrize("ess_raw, line", [
    ({"power_limit_pu": -1.0}, "ess.power_limit_pu: expected null (unlimited) or a power limit >= 0 in pu, found -1.0"),
    ({"energy_pu_s": 0}, "ess.energy_pu_s: expected null (unlimited) or an energy capacity > 0 in pu s, found 0"),
    ({"soc0": 1.5}, "ess.soc0: expected a state of charge 0 <= soc0 <= 1, found 1.5"),
    ({"soc0": float("nan")}, "ess.soc0: expected a state of charge 0 <= soc0 <= 1, found nan"),
    ({"G11": {"soc0": 0.2}}, "ess.G11: expected no such key"),
    ({"G9": 3.0}, "ess.G9: expected a mapping, found 3.0"),
    ({"G9": {"power": 1.0}}, "ess.G9.power: expected no such key"),
    ({"G9": {"energy_pu_s": "big"}}, "ess.G9.energy_pu_s: expected null (unlimited) or an energy capacity > 0"),
    ([1.0], "ess: expected a mapping, found a list of 1"),
])
def test_a_bad_ess_section_is_one_line_naming_the_key(ess_raw, line):
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"name": "bad", "ess": ess_raw})
    assert len(err.value.problems) == 1 and line in str(err.value)


ess_keys = st.sampled_from(["power_limit_pu", "energy_pu_s", "soc0", "G1", "G9", "G11", "default", "p"])
ess_values = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-2, 5), st.floats(allow_nan=True),
                                    st.text(max_size=4)),
                          lambda c: st.lists(c, max_size=2) | st.dictionaries(ess_keys, c, max_size=3), max_leaves=6)


@settings(max_examples=300, deadline=None)
@given(ess_values)
def test_any_ess_section_gives_a_scenario_or_a_scenario_error(raw):
    try:
        sc = parse_scenario({"name": "fuzz", "ess": raw})
    except ScenarioError as exc:
        assert exc.problems
        return
    r = sc.ess_ratings
    assert r is None or (np.all(r.power_limit >= 0) and np.all(r.energy > 0) and np.all((r.soc0 >= 0) & (r.soc0 <= 1)))


# --- the metrics -----------------------------------------------------------------------------

def test_the_ess_figures_by_hand():
    held = np.array([[1.0, 0.0], [-2.0, 0.0], [0.5, 0.0], [1.0, 0.0]])  # dt 0.5 s: 2 s of steps
    assert metrics.ess_energy(held, 0.5).tolist() == [2.25, 0.0]  # (1 + 2 + 0.5 + 1) x 0.5
    assert metrics.ess_peak(held).tolist() == [2.0, 0.0]
    assert metrics.ess_steady(held, 0.5, tail_s=1.0).tolist() == [0.75, 0.0]  # the last two steps
    assert metrics.ess_steady(held, 0.5, tail_s=100.0).tolist() == [1.125, 0.0]  # all of them
    assert metrics.pu_s_to_mwh(2.25, 100.0) == 0.0625


def test_the_time_to_synchronism_by_hand():
    t = np.arange(11.0)
    omega = np.full((11, 4), 0.5)  # the reference drifts at 0.5 rad/s: never within a band of 0
    omega[:4, 1] += 1.0  # apart from it until t = 3
    delta = np.zeros((11, 4))
    delta[:, 2] = np.minimum(t, 7.0)  # one pole slip, counted at t = 6 (6 >= 2 pi - 1)
    assert metrics.pole_slips(delta).tolist() == [0, 0, 1, 0]
    assert metrics.last_slip_sample(delta).tolist() == [-1, -1, 6, -1]
    sync = metrics.synchronism_time(t, delta, omega, 1.0, 0.01)
    assert sync.tolist() == [0.0, 3.0, 5.0, 0.0]  # from activation at 1 s; G4 moves with the reference
    assert metrics.stability_time(t, omega, 1.0, 0.01).tolist() == [INF] * 4
    omega[-1, 3] = 2.0
    assert math.isinf(metrics.synchronism_time(t, delta, omega, 1.0, 0.01)[3])


def test_run_metrics_holds_the_ess_figures_per_generator_and_for_the_agents(model):
    sc = parse_scenario({"name": "m", "plant": {"dt": 0.5, "horizon": 2.0, "metrics_window": 2.0}})
    t = np.arange(5) * 0.5
    zeros = np.zeros((5, 10))
    p = np.zeros((5, 10))
    p[:, 0] = [4.0, 4.0, 4.0, 4.0, 99.0]  # the reference: not in the system figures; sample 4 is past the window
    p[:, 8] = [1.0, -2.0, 0.5, 1.0, 99.0]  # G9
    p[:, 9] = [0.0, 0.0, 0.0, -3.0, 99.0]  # G10
    m = run_metrics(t, zeros, zeros, p, sc, model.case)
    g9 = m["generators"]["G9"]
    assert g9["ess_energy_pu_s"] == 2.25 and g9["ess_energy_mwh"] == 0.0625 and g9["ess_peak_pu"] == 2.0
    assert g9["ess_steady_pu"] == 1.125 and g9["ess_soc_end"] is None and g9["sync_time_s"] == 0.0
    assert m["generators"]["G1"]["ess_energy_pu_s"] == 8.0
    assert m["ess_energy_pu_s"] == 2.25 + 1.5 and m["ess_peak_pu"] == 3.0 and m["ess_rated"] is False
    assert m["time_to_synchronism_s"] == 0.0
    assert metric_value(m, "generators.G9.ess_energy_mwh", "G1") == 0.0625  # an experiment table's value
    assert metric_value(m, "top.ess_peak_pu.1", "G1") == ("G10", 3.0, None)
    soc = np.full((5, 10), 0.25)
    assert run_metrics(t, zeros, zeros, p, sc, model.case, p, soc)["generators"]["G9"]["ess_soc_end"] == 0.25
