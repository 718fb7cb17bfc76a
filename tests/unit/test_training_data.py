"""The training data and targets: several training faults (``training.faults``), the
transient/tail balance (``training.balance``, ``agents/balance.py``), the merging of several
training runs into one data set per client; no process, no training."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fedgrid.agents.balance import Balance, balanced_index, run_starts
from fedgrid.agents.features import LocalData
from fedgrid.plant.faults import PAPER_FAULTS
from fedgrid.plant.network import load_ieee39
from fedgrid.testbed.contracts.names import Phase
from fedgrid.testbed.contracts.rundir import (
    TRAINING_DIR,
    data_path,
    keep_training_run,
    merge_training_data,
    training_run_dir,
)
from fedgrid.testbed.contracts.scenario import TRAINING_FIELDS, ScenarioError, parse_scenario
from fedgrid.testbed.runs.model_cache import key_material, model_key
from fedgrid.testbed.runs.phases import collect
from tests.support import short_training

IEEE39_FAULTS = load_ieee39().faults  # F1..F5, T1..T4 (plant/data/ieee39/faults.csv)

DT = 0.01


def run_t(t_act: float, n: int) -> np.ndarray:
    """The time column of one training run: n steps from activation."""
    return t_act + DT * np.arange(n)


def data_of(t: np.ndarray, offset: float = 0.0) -> LocalData:
    n = len(t)
    return LocalData(np.linspace(-1, 1, n) + offset, np.linspace(0, 0.5, n), np.zeros(n), t, np.arange(n) + offset)


def without_fault(training: dict) -> dict:
    return {k: v for k, v in training.items() if k != "fault"}


def problems_of(raw: dict) -> list[str]:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(raw)
    return [str(p) for p in exc.value.problems]


# --- the balance: which samples local training uses ------------------------------------------

def test_a_data_set_of_two_runs_is_split_where_its_time_starts_again():
    t = np.concatenate((run_t(0.75, 500), run_t(0.75, 300)))
    assert run_starts(t).tolist() == [0, 500]
    assert run_starts(np.zeros(0)).tolist() == []


def test_the_balance_keeps_each_runs_transient_whole_and_strides_its_tail():
    t = np.concatenate((run_t(0.75, 5000), run_t(0.75, 3000)))  # two runs: 50 s and 30 s
    idx = balanced_index(t, Balance(transient_s=20.0, tail_stride=10))
    for a, b in ((0, 5000), (5000, 8000)):
        mine = idx[(idx >= a) & (idx < b)]
        transient = mine[t[mine] - t[a] < 20.0]
        assert transient.tolist() == list(range(a, a + 2000))  # the first 20 s of the run, every sample
        tail = mine[t[mine] - t[a] >= 20.0]
        assert tail.tolist() == list(range(a + 2000, b, 10))  # then every 10th, from the first tail sample
    assert np.all(np.diff(idx) > 0)


def test_a_balance_that_keeps_everything_is_the_identity():
    t = np.concatenate((run_t(0.75, 700), run_t(1.0, 400)))
    assert balanced_index(t, Balance(transient_s=0.0, tail_stride=1)).tolist() == list(range(1100))
    assert balanced_index(t, Balance(transient_s=1e9, tail_stride=7)).tolist() == list(range(1100))


@settings(max_examples=60, deadline=None)
@given(runs=st.lists(st.integers(1, 400), min_size=1, max_size=4), transient_s=st.floats(0.0, 5.0),
       stride=st.integers(1, 50))
def test_the_balance_keeps_what_it_promises_on_any_data_set(runs, transient_s, stride):
    t = np.concatenate([run_t(0.75, n) for n in runs])
    idx = balanced_index(t, Balance(transient_s, stride))
    kept = set(idx.tolist())
    start = 0
    for n in runs:
        rel = t[start:start + n] - t[start]
        tail = [start + i for i in range(n) if rel[i] >= transient_s]
        want = {start + i for i in range(n) if rel[i] < transient_s} | set(tail[::stride])
        assert {i for i in kept if start <= i < start + n} == want
        start += n


def test_subset_and_concat_keep_every_column_together():
    a, b = data_of(run_t(0.75, 10)), data_of(run_t(0.75, 6), offset=100.0)
    both = LocalData.concat([a, b])
    assert len(both) == 16 and both.p_a[10] == 100.0 and both.t[10] == 0.75
    sub = both.subset(np.array([0, 10, 15]))
    assert sub.omega.tolist() == [both.omega[0], both.omega[10], both.omega[15]]
    assert sub.p_a.tolist() == [0.0, 100.0, 105.0]
    with pytest.raises(ValueError):
        LocalData.concat([])


def test_an_fl_client_trains_on_the_balanced_rows_and_on_all_without_a_balance():
    from fedgrid.agents.roles.fl_client import FLClientRole

    data = LocalData.concat([data_of(run_t(0.75, 3000)), data_of(run_t(0.75, 2500), offset=1.0)])
    plain = parse_scenario(short_training())
    balanced = parse_scenario(short_training(training={"balance": {"transient_s": 10.0, "tail_stride": 4}}))
    identity = parse_scenario(short_training(training={"balance": {"transient_s": 0.0, "tail_stride": 1}}))
    x_all, y_all = data.xy(True, FLClientRole("G2", plain, data).spec.scaling)
    role = FLClientRole("G2", plain, data)
    assert np.array_equal(role.x, x_all) and np.array_equal(role.y, y_all)
    same = FLClientRole("G2", identity, data)
    assert np.array_equal(same.x, x_all) and np.array_equal(same.y, y_all)
    idx = balanced_index(data.t, Balance(10.0, 4))
    sub = FLClientRole("G2", balanced, data)
    assert np.array_equal(sub.x, x_all[idx]) and np.array_equal(sub.y, y_all[idx])
    assert len(idx) == 1000 + 500 + 1000 + 375  # per run: 10 s whole, then every 4th of the rest


# --- training.faults and training.balance in the scenario ------------------------------------

def test_the_default_training_is_f1_alone_and_its_cache_key_has_no_new_key():
    sc = parse_scenario(short_training())
    assert sc.training.faults is None and sc.training.balance is None
    assert [f.name for f in sc.training.runs] == ["F1"]
    assert sc.training_scenario().name == f"{sc.name}_training"
    material = key_material(sc)["training"]
    assert set(material) == set(TRAINING_FIELDS) - {"faults", "balance", "target"}  # as before these keys existed
    one = short_training(training={"faults": ["F1"]})
    one["training"] = without_fault(one["training"])
    assert parse_scenario(one) == sc and model_key(parse_scenario(one)) == model_key(sc)  # a list of one is the same run
    assert model_key(parse_scenario(short_training(training={"balance": None}))) == model_key(sc)


def test_several_training_faults_are_runs_in_order_and_enter_the_cache_key():
    raw = short_training(training={"faults": ["F1", "T1", {"bus": 16, "trip": [[16, 21]], "t_clear": 0.8}]})
    raw["training"] = without_fault(raw["training"])
    sc = parse_scenario(raw)
    runs = sc.training.runs
    assert [(f.name, f.bus, f.trip) for f in runs] == [("F1", 17, ((17, 18),)), ("T1", 4, ((4, 14),)),
                                                        (None, 16, ((16, 21),))]
    assert sc.training.fault == runs[0]
    assert [sc.training_scenario(k).name for k in range(3)] == [f"{sc.name}_training{k}" for k in (1, 2, 3)]
    third = sc.training_scenario(2)
    assert third.fault == runs[2] and [e.t for e in third.events] == [0.5, 0.8, 0.8]
    with pytest.raises(ValueError, match="3 training run"):
        sc.training_scenario(3)
    assert parse_scenario(sc.to_dict()) == sc  # the resolved scenario reads back (what the nodes load)
    assert "fault" not in sc.to_dict()["training"]
    assert model_key(sc) != model_key(parse_scenario(short_training()))
    balanced = parse_scenario(short_training(training={"balance": {}}))
    assert balanced.training.balance == Balance()
    assert model_key(balanced) != model_key(parse_scenario(short_training()))


@pytest.mark.parametrize("faults, expected", [
    ("F1", "training.faults: expected a non-empty list of faults"),
    ([], "training.faults: expected a non-empty list of faults"),
    (["F1", "X9"], "training.faults[1].name: expected one of F1 | F2 | F3 | F4 | F5 | T1 | T2 | T3 | T4"),
    (["F1", {"bus": 39, "trip": [[1, 39], [9, 39]]}], "training.faults[1].lines: expected a network that stays connected"),
    (["F1", {"bus": 16, "trip": [[16, 21]], "t_clear": 20.0}], "training.faults[1].t_clear: expected a time on a step"),
    (["F1", {"trip": [[16, 21]]}], "training.faults[1].bus: expected a bus number"),
])
def test_a_bad_training_fault_list_is_one_line_naming_the_entry(faults, expected):
    raw = short_training(training={"faults": faults})
    raw["training"] = without_fault(raw["training"])
    problems = problems_of(raw)
    assert len(problems) == 1 and problems[0].startswith(expected), problems


def test_training_fault_and_faults_together_are_one_error():
    problems = problems_of(short_training(training={"fault": "F1", "faults": ["F1", "T2"]}))
    assert problems == ["training.faults: expected either training.fault or training.faults, not both, found both"]


def test_a_training_fault_that_islands_the_network_is_refused():
    problems = problems_of(short_training(training={"fault": {"bus": 39, "trip": [[1, 39], [9, 39]]}}))
    assert len(problems) == 1 and problems[0].startswith("training.fault.lines: expected a network that stays connected")


@pytest.mark.parametrize("balance, expected", [
    (5, "training.balance: expected a mapping"),
    ({"transient_s": -1.0}, "training.balance.transient_s: expected a duration >= 0"),
    ({"tail_stride": 0}, "training.balance.tail_stride: expected an integer >= 1"),
    ({"tail_stride": float("nan")}, "training.balance.tail_stride: expected an integer >= 1"),
    ({"stride": 3}, "training.balance.stride: expected no such key"),
])
def test_a_bad_balance_is_one_line(balance, expected):
    problems = problems_of(short_training(training={"balance": balance}))
    assert len(problems) == 1 and problems[0].startswith(expected), problems


def test_the_training_contingencies_are_not_the_papers_and_keep_ieee39_connected():
    assert set(PAPER_FAULTS) == {"F1", "F2", "F3", "F4", "F5"}
    extra = [n for n in IEEE39_FAULTS if n not in PAPER_FAULTS]
    assert extra == ["T1", "T2", "T3", "T4"]
    paper_buses = {IEEE39_FAULTS[n].bus for n in PAPER_FAULTS}
    for name in extra:
        assert IEEE39_FAULTS[name].bus not in paper_buses
        assert IEEE39_FAULTS[name].bus in IEEE39_FAULTS[name].trip[0]  # an adjacent line
        raw = short_training(training={"fault": name})
        assert parse_scenario(raw).training.fault.name == name  # valid: no island, lines of the case


# --- the collect phase of several runs --------------------------------------------------------

class FakeCollect:
    """A phase shell whose collect phase leaves what a real one leaves (a trajectory file and
    each agent's data), with run-specific values."""

    def __init__(self, out, gens):
        self.out, self.gens, self.calls, self.disturbed = out, gens, [], []

    def run_phase(self, phase, training_run=0):
        assert phase == Phase.COLLECT
        self.calls.append(training_run)
        (self.out / TRAINING_DIR).mkdir(parents=True, exist_ok=True)
        (self.out / TRAINING_DIR / "trajectory.npz").write_bytes(b"run %d" % training_run)
        for i, g in enumerate(self.gens):
            data_of(run_t(0.75, 5 + training_run + i), offset=100.0 * training_run).save(data_path(self.out, g))


def test_several_runs_are_kept_apart_and_merged_into_one_data_set_per_client(tmp_path):
    raw = short_training(training={"faults": ["F1", "T1", "T2"]})
    raw["training"] = without_fault(raw["training"])
    sc = parse_scenario(raw)
    gens = ["G2", "G3"]
    shell = FakeCollect(tmp_path, gens)
    collect(sc, tmp_path, shell)
    assert shell.calls == [0, 1, 2]
    for k in range(3):
        assert (training_run_dir(tmp_path, k) / "trajectory.npz").read_bytes() == b"run %d" % k
    for i, g in enumerate(gens):
        merged = LocalData.load(data_path(tmp_path, g))
        parts = [LocalData.load(training_run_dir(tmp_path, k) / "data" / f"{g}.npz") for k in range(3)]
        assert [len(p) for p in parts] == [5 + i, 6 + i, 7 + i]
        want = LocalData.concat(parts)
        assert all(np.array_equal(getattr(merged, f), getattr(want, f)) for f in LocalData.FIELDS)
        assert run_starts(merged.t).tolist() == [0, 5 + i, 11 + 2 * i]
    assert sorted(p.name for p in (tmp_path / TRAINING_DIR).iterdir()) == ["data", "run1", "run2", "run3"]


def test_one_training_fault_collects_as_before(tmp_path):
    shell = FakeCollect(tmp_path, ["G2"])
    collect(parse_scenario(short_training()), tmp_path, shell)
    assert shell.calls == [0]
    assert sorted(p.name for p in (tmp_path / TRAINING_DIR).iterdir()) == ["data", "trajectory.npz"]


def test_a_kept_run_replaces_an_earlier_copy_of_itself(tmp_path):
    for content in (b"old", b"new"):
        (tmp_path / TRAINING_DIR).mkdir(parents=True, exist_ok=True)
        (tmp_path / TRAINING_DIR / "trajectory.npz").write_bytes(content)
        keep_training_run(tmp_path, 0)
    assert (training_run_dir(tmp_path, 0) / "trajectory.npz").read_bytes() == b"new"
    assert merge_training_data(tmp_path, 1) == {}  # no agent data: nothing to merge


# --- the target: the recorded label or its transient part -------------------------------------

def test_the_transient_target_is_each_runs_label_less_its_last_value():
    from fedgrid.agents.targets import rest_labels, with_target

    a, b = data_of(run_t(0.75, 8)), data_of(run_t(0.75, 5), offset=50.0)
    both = LocalData.concat([a, b])
    assert rest_labels(both).tolist() == [7.0] * 8 + [54.0] * 5
    moved = with_target(both, "p_a_transient")
    assert moved.p_a.tolist() == [float(i - 7) for i in range(8)] + [float(i - 4) for i in range(5)]
    assert moved.p_a[7] == 0.0 and moved.p_a[-1] == 0.0  # at rest: 0 for every run
    assert all(np.array_equal(getattr(moved, k), getattr(both, k)) for k in ("omega", "delta_dev", "rocof", "t"))
    assert with_target(both, "p_a") is both
    with pytest.raises(ValueError, match="unknown training target"):
        with_target(both, "p_u")


def test_the_target_is_off_by_default_and_enters_the_cache_key_when_set():
    from fedgrid.agents.roles.fl_client import FLClientRole
    from fedgrid.agents.targets import with_target

    plain = parse_scenario(short_training())
    moved = parse_scenario(short_training(training={"target": "p_a_transient"}))
    assert plain.training.target == "p_a" and "target" not in key_material(plain)["training"]
    assert model_key(parse_scenario(short_training(training={"target": "p_a"}))) == model_key(plain)
    assert model_key(moved) != model_key(plain)
    data = LocalData.concat([data_of(run_t(0.75, 3000)), data_of(run_t(0.75, 2000), offset=3.0)])
    role = FLClientRole("G2", moved, data)
    want = with_target(data, "p_a_transient").xy(True, role.spec.scaling)
    assert np.array_equal(role.x, want[0]) and np.array_equal(role.y, want[1])
    assert problems_of(short_training(training={"target": "p_u"}))[0].startswith("training.target: expected")


def test_the_settled_share_counts_each_runs_samples_after_its_last_excursion():
    from fedgrid.testbed.tools.steady_bias import settled_share

    a, b = data_of(run_t(0.75, 10)), data_of(run_t(0.75, 10))
    a.omega[:] = 0.0
    a.omega[3] = 0.5  # run 1 settles for good after sample 3: 6 of 10
    b.omega[:] = 0.0  # run 2 is settled throughout: 10 of 10
    assert settled_share(LocalData.concat([a, b]), band=0.01) == pytest.approx(16 / 20)
