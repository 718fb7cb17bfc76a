"""The paper's metrics on small signals whose answers are known."""

import math

import numpy as np

from fedgrid.plant import metrics


def test_nadir_is_max_abs():
    w = np.array([[0.0, 1.0], [-3.0, 0.5], [2.0, -0.2]])
    assert np.allclose(metrics.nadir(w), [3.0, 1.0])


def test_stability_time():
    t = np.arange(0, 10.01, 1.0)
    w = np.zeros((len(t), 3))
    w[:5, 0] = 1.0  # outside until t=4, inside from t=5: settled 5 - 1 = 4 s after activation at 1 s
    w[-1, 1] = 1.0  # outside at the end: inf
    st = metrics.stability_time(t, w, 1.0, 0.01)
    assert st[0] == 4.0 and math.isinf(st[1]) and st[2] == 0.0
    assert math.isinf(metrics.system_stability_time(st))
    assert metrics.system_stability_time(np.array([1.0, 2.0])) == 1.5


def test_rocof_is_backward_difference():
    w = np.array([[0.0], [0.1], [0.3]])
    assert np.allclose(metrics.rocof(w, 0.1), [[0.0], [1.0], [2.0]])


def test_low_pass_filter_formula():
    x = np.ones((3, 1))
    y = metrics.filtered_rocof(x, 0.5, 0.5)  # a = 0.5
    assert np.allclose(y[:, 0], [0.5, 0.75, 0.875])


def test_destabilizing_fraction():
    rocof = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])
    # with tau -> 0 the filter passes the signal through
    p_u = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [1.0, -1.0]])
    df = metrics.destabilizing_fraction(p_u, rocof, 1.0, 1e-12, 0)
    assert np.allclose(df, [75.0, 0.0])
    assert np.allclose(metrics.destabilizing_fraction(p_u, rocof, 1.0, 1e-12, 2), [50.0, 0.0])


def test_angle_spread_from_coi():
    d = np.array([[0.0, 0.0], [1.0, -1.0]])
    assert np.allclose(metrics.angle_spread_from_coi(d, np.array([1.0, 1.0])), [0.0, 1.0])


def test_pole_slips_count_whole_turns_against_g1():
    t = np.linspace(0.0, 1.0, 101)[:, None]
    swing_back = 4.0 * np.sin(np.pi * t)  # beyond pi and back: no slip
    one_pole = 2.0 * np.pi * t + 0.3 * np.sin(9 * t)  # one turn ahead, in step again
    group = np.hstack([-0.2 * 2 * np.pi * t, *([0.8 * 2 * np.pi * t] * 2)])  # two machines slip together vs G1
    d = np.hstack([np.zeros_like(t), swing_back, one_pole, 37.4 * 2 * np.pi * t])
    assert metrics.pole_slips(d).tolist() == [0, 0, 1, 37]
    assert metrics.pole_slips(group).tolist() == [0, 1, 1]
    assert metrics.pole_slips(d + 5.0).tolist() == [0, 0, 1, 37]  # a common angle changes nothing
    out_and_back = np.hstack([np.zeros_like(t), 2 * np.pi * 30 * np.sin(np.pi * t)])  # 30 ahead, wound back
    assert metrics.pole_slips(out_and_back).tolist() == [0, 60]
    near = np.hstack([np.zeros_like(t), (2 * np.pi - 1.05) * np.sin(np.pi * t)])  # not quite the next pole
    assert metrics.pole_slips(near).tolist() == [0, 0]


def test_slip_text_names_who_slipped_and_runs_neighbours_together():
    from fedgrid.testbed.runs.run_metrics import slip_text

    def of(counts):
        return slip_text({"generators": {f"G{i + 1}": {"pole_slips": n} for i, n in enumerate(counts)}})

    assert of([0] * 10) == "none"
    assert of([0] * 8 + [37, 0]) == "G9 37"
    assert of([0, 2] + [1] * 8) == "G2 2, G3..G10 1"
