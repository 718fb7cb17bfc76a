"""Per-client models: the strategies' maths against hand-computed answers (cosine grouping,
groups from the case, FedPer's body, Ditto's personal models and proximal direction), the
rounds' checkpoint and resume with every model, ``model.npz`` with per-client models (and
the single-model file byte for byte as before), and the wire's new fields under bad input."""

import hashlib
import json

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fedgrid.agents.model_set import ModelSet
from fedgrid.agents.policy import MODEL_FORMAT, ModelSpec, load_model, load_model_set, save_model
from fedgrid.agents.roles.model_fetch import ModelFetch
from fedgrid.agents.training import proximal_gradient
from fedgrid.server.rounds import FederatedRounds
from fedgrid.server.strategies import (
    REGISTRY,
    ClientUpdate,
    ClusteredFL,
    CoherentGroups,
    Ditto,
    FedAvg,
    FedPer,
    Strategy,
    local_plan,
    make_strategy,
)
from fedgrid.server.strategies.groups import cosine_groups, cosine_similarity
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.protocol import kinds_for_topic
from fedgrid.testbed.contracts.rundir import RoundFiles
from fedgrid.testbed.contracts.scenario import parse_scenario

SPEC = ModelSpec((4, 3, 1), 2)
NAMES = ("layers.0.coeffs", "layers.1.coeffs")
GENS = tuple(f"G{i}" for i in range(1, 11))


def model(value: float) -> dict:
    """A model of SPEC with every coefficient ``value``."""
    return {k: np.full(s, float(value)) for k, s in SPEC.shapes().items()}


def update(client, rnd, params, personal=None):
    return ClientUpdate(client, rnd, params, 100, 0.5, personal)


def shifted(base: dict, direction: np.ndarray) -> dict:
    """``base`` plus a flat ``direction`` laid over its parameters (names sorted)."""
    out, i = {}, 0
    for k in sorted(base):
        n = base[k].size
        out[k] = base[k] + direction[i:i + n].reshape(base[k].shape)
        i += n
    return out


SIZE = sum(int(np.prod(s)) for s in SPEC.shapes().values())  # 36 + 9 = 45


def unit(i: int, scale: float = 1.0) -> np.ndarray:
    e = np.zeros(SIZE)
    e[i] = scale
    return e


# --- clustered (cosine similarity of the updates) ---------------------------------------------

def test_cosine_similarity_and_single_linkage_by_hand():
    d = [np.array([1.0, 0.0]), np.array([1.0, 1.0]), np.array([0.0, 2.0]), np.array([0.0, 0.0])]
    sim = cosine_similarity(d)
    r = 1 / np.sqrt(2)
    assert sim[0, 1] == pytest.approx(r) and sim[1, 2] == pytest.approx(r) and sim[0, 2] == pytest.approx(0.0)
    assert sim[3].tolist() == [0.0] * 4 and sim[0, 0] == pytest.approx(1.0)
    # four clients, two directions: the two pairs
    dirs = [np.array([1.0, 0.1]), np.array([2.0, 0.0]), np.array([0.0, 1.0]), np.array([0.1, 3.0])]
    assert cosine_groups(["A", "B", "C", "D"], cosine_similarity(dirs), 2) == {"A": 0, "B": 0, "C": 1, "D": 1}
    assert cosine_groups(["A", "B", "C", "D"], cosine_similarity(dirs), 1) == {c: 0 for c in "ABCD"}
    assert cosine_groups(["A", "B", "C", "D"], cosine_similarity(dirs), 4) == {"A": 0, "B": 1, "C": 2, "D": 3}


def test_clustered_splits_at_its_round_into_group_means_and_keeps_the_groups():
    clients = ["G2", "G3", "G4", "G5"]
    s = ClusteredFL({c: 1.0 for c in clients}, clusters=2, split_round=2)
    g0 = model(0.0)
    # G2, G3 move along coefficient 0, G4, G5 along coefficient 40 (another layer)
    moves = {"G2": unit(0, 1.0), "G3": unit(0, 3.0), "G4": unit(40, 2.0), "G5": unit(40, 4.0)}
    ups = [update(c, 1, shifted(g0, moves[c])) for c in clients]
    first, w = s.aggregate_models(ups, ModelSet(g0))
    assert not first.per_client and w == {c: 0.25 for c in clients}  # round 1 < split_round: one FedAvg model
    ups = [update(c, 2, shifted(first.params, moves[c])) for c in clients]
    split, w = s.aggregate_models(ups, first)
    assert split.assign == {"G2": 0, "G3": 0, "G4": 1, "G5": 1} and len(split.models) == 2
    assert w == {c: 0.5 for c in clients}  # within each group
    a = split.for_client("G2")
    # group {G2, G3}: coefficient 0 of the round-1 model (the mean of 1, 3, 0, 0) plus the mean of 1 and 3
    assert a["layers.0.coeffs"].ravel()[0] == pytest.approx(1.0 + 2.0)
    assert a["layers.1.coeffs"].ravel()[40 - 36] == pytest.approx(1.5)  # untouched by this group in round 2
    b = split.for_client("G5")  # coefficient 40 (the mean of 0, 0, 2, 4 after round 1) plus the mean of 2 and 4
    assert b["layers.1.coeffs"].ravel()[4] == pytest.approx(1.5 + 3.0) and b["layers.0.coeffs"].ravel()[0] == pytest.approx(1.0)
    assert split.for_client("G2") is split.for_client("G3")  # one model per group
    # the global model stays the mean over every participant
    assert split.params["layers.0.coeffs"].ravel()[0] == pytest.approx(1.0 + 1.0)
    # round 3: only G4 takes part; the group of G2, G3 keeps its model; the groups stay
    third, w = s.aggregate_models([update("G4", 3, shifted(b, unit(40, 8.0)))], split)
    assert third.assign == split.assign and w == {"G4": 1.0}
    assert np.array_equal(third.for_client("G2")["layers.0.coeffs"], a["layers.0.coeffs"])
    assert third.for_client("G5")["layers.1.coeffs"].ravel()[4] == pytest.approx(b["layers.1.coeffs"].ravel()[4] + 8.0)


def test_a_client_absent_at_the_split_stays_on_the_global_model():
    clients = ["G2", "G3", "G4"]
    s = ClusteredFL({c: 1.0 for c in clients}, clusters=2, split_round=1)
    g0 = model(0.0)
    split, w = s.aggregate_models([update("G2", 1, shifted(g0, unit(0))), update("G3", 1, shifted(g0, unit(40)))],
                                  ModelSet(g0))
    assert split.assign == {"G2": 0, "G3": 1} and split.entry("G4") == -1
    later, w = s.aggregate_models([update("G4", 2, shifted(split.params, unit(1, 2.0)))], split)
    assert w == {"G4": 1.0} and later.params["layers.0.coeffs"].ravel()[1] == pytest.approx(2.0)
    assert later.for_client("G4") is later.params


# --- coherent groups (from the case) ----------------------------------------------------------

def test_coherent_groups_average_within_each_group_with_inertia_weights():
    groups = {"G2": 0, "G3": 1, "G4": 0}
    h = {"G2": 30.0, "G3": 35.0, "G4": 10.0}
    s = CoherentGroups(groups, h, inertia_weighted=1)
    ups = [update("G2", 1, model(1.0)), update("G3", 1, model(5.0)), update("G4", 1, model(3.0))]
    out, w = s.aggregate_models(ups, ModelSet(model(0.0)))
    assert w == pytest.approx({"G2": 0.75, "G3": 1.0, "G4": 0.25})
    assert out.for_client("G2")["layers.0.coeffs"].flat[0] == pytest.approx(0.75 * 1 + 0.25 * 3)
    assert out.for_client("G3")["layers.1.coeffs"].flat[0] == pytest.approx(5.0)
    assert out.params["layers.0.coeffs"].flat[0] == pytest.approx((30 * 1 + 35 * 5 + 10 * 3) / 75)
    assert len(out.models) == 2
    again, _ = s.aggregate_models([update("G3", 2, model(7.0))], out)  # group 0 absent: keeps its model
    assert again.for_client("G4")["layers.0.coeffs"].flat[0] == pytest.approx(1.5)
    with pytest.raises(ValueError):
        CoherentGroups({"G2": 0}, h)


# --- FedPer -----------------------------------------------------------------------------------

def test_fedper_averages_only_the_body_and_keeps_each_head():
    ups = [update("G2", 1, model(1.0)), update("G3", 1, model(3.0))]
    out, w = FedPer(head_layers=1).aggregate_models(ups, ModelSet(model(0.0)))
    assert w == {"G2": 0.5, "G3": 0.5}
    for c, own in (("G2", 1.0), ("G3", 3.0)):
        m = out.for_client(c)
        assert np.all(m["layers.0.coeffs"] == 2.0)  # the body: the mean
        assert np.all(m["layers.1.coeffs"] == own)  # the head: its own
    assert out.entry("G4") == -1 and np.all(out.params["layers.1.coeffs"] == 2.0)
    later, _ = FedPer().aggregate_models([update("G3", 2, model(5.0))], out)  # G2 absent: keeps its model
    assert np.all(later.for_client("G2")["layers.1.coeffs"] == 1.0) and np.all(later.for_client("G2")["layers.0.coeffs"] == 2.0)
    assert np.all(later.for_client("G3")["layers.0.coeffs"] == 5.0)
    # head_layers beyond the network keeps one body layer
    out2, _ = FedPer(head_layers=5).aggregate_models(ups, ModelSet(model(0.0)))
    assert np.all(out2.for_client("G2")["layers.0.coeffs"] == 2.0)


# --- Ditto ------------------------------------------------------------------------------------

def test_ditto_global_is_the_mean_and_each_client_deploys_its_personal_model():
    ups = [update("G2", 1, model(1.0), model(10.0)), update("G3", 1, model(3.0), model(30.0))]
    out, w = Ditto(lam=0.5).aggregate_models(ups, ModelSet(model(0.0)))
    assert np.all(out.params["layers.0.coeffs"] == 2.0) and w == {"G2": 0.5, "G3": 0.5}
    assert np.all(out.for_client("G2")["layers.1.coeffs"] == 10.0) and np.all(out.for_client("G3")["layers.0.coeffs"] == 30.0)
    assert local_plan("ditto", {"lam": 0.5}).personal_lambda == 0.5 and local_plan("fedper").personal_lambda is None


def test_dittos_proximal_step_points_from_the_personal_model_to_the_global_one():
    v, w_g = model(2.0), model(-1.0)
    v["layers.0.coeffs"].flat[3] = -4.0
    g = proximal_gradient(v, w_g, 0.5)
    assert g["layers.1.coeffs"].flat[0] == pytest.approx(0.5 * 3.0)
    assert g["layers.0.coeffs"].flat[3] == pytest.approx(0.5 * -3.0)
    step = {k: v[k] - 0.1 * g[k] for k in v}  # a descent step shrinks the distance to the global model
    dist = lambda a: sum(float(np.sum((a[k] - w_g[k]) ** 2)) for k in a)  # noqa: E731
    assert dist(step) == pytest.approx((1 - 0.05) ** 2 * dist(v))


def test_rounds_under_ditto_need_a_personal_model_in_every_update(tmp_path):
    s = FederatedRounds(Ditto(), model(0.0), ["G2", "G3"], 2, 1, RoundFiles(tmp_path))
    assert s.offer(update("G2", 1, model(1.0))) == "no personal model"
    bad = model(1.0)
    bad["layers.0.coeffs"] = np.full((4, 3, 3), np.nan)
    assert s.offer(update("G2", 1, model(1.0), bad)).startswith("personal model of wrong")
    assert s.offer(update("G2", 1, model(1.0), {"layers.0.coeffs": np.zeros(2)})).startswith("personal model of wrong")
    assert s.offer(update("G2", 1, model(1.0), model(4.0))) is None


# --- rounds, checkpoint, resume ---------------------------------------------------------------

def test_checkpoint_and_resume_keep_every_clients_model(tmp_path):
    clients = ["G2", "G3", "G4"]
    s = FederatedRounds(FedPer(), model(0.0), clients, 3, 1, RoundFiles(tmp_path))
    for c, v in zip(clients, (1.0, 2.0, 6.0)):
        assert s.offer(update(c, 1, model(v))) is None
    s.close()
    assert s.models.per_client
    r = FederatedRounds.resume(FedPer(), model(0.0), clients, 3, 1, RoundFiles(tmp_path))
    assert r.completed == 1 and r.models.assign == s.models.assign
    for c in clients:
        assert all(np.array_equal(r.models.for_client(c)[k], s.models.for_client(c)[k]) for k in NAMES)
    assert all(np.array_equal(r.global_params[k], s.global_params[k]) for k in NAMES)


def test_a_resumed_clustered_training_ends_with_the_models_of_an_uninterrupted_one(tmp_path):
    clients = ["G2", "G3", "G4", "G10"]
    moves = {"G2": unit(0, 1.0), "G3": unit(0, 2.0), "G4": unit(40, 3.0), "G10": unit(40, 1.0)}

    def play(state, until):
        while state.completed < until:
            for c in clients:
                start = state.models.for_client(c)
                assert state.offer(update(c, state.current, shifted(start, moves[c] * state.current))) is None
            state.close()
        return state

    strategy = ClusteredFL({c: 1.0 for c in clients}, clusters=2, split_round=1)
    whole = play(FederatedRounds(strategy, model(0.0), clients, 3, 1, RoundFiles(tmp_path / "a")), 3)
    (tmp_path / "b").mkdir()
    play(FederatedRounds(strategy, model(0.0), clients, 3, 1, RoundFiles(tmp_path / "b")), 2)  # then the aggregator dies
    resumed = play(FederatedRounds.resume(strategy, model(0.0), clients, 3, 1, RoundFiles(tmp_path / "b")), 3)
    assert resumed.models.assign == whole.models.assign == {"G2": 0, "G3": 0, "G4": 1, "G10": 1}
    assert same_set(resumed.models, whole.models)
    save_model(tmp_path / "a.npz", SPEC, whole.global_params, {}, whole.models)
    save_model(tmp_path / "b.npz", SPEC, resumed.global_params, {}, resumed.models)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


def same_set(a: ModelSet, b: ModelSet) -> bool:
    return (a.assign == b.assign and len(a.models) == len(b.models)
            and all(np.array_equal(x[k], y[k]) for x, y in zip((a.params, *a.models), (b.params, *b.models)) for k in x))


def test_a_single_model_strategys_checkpoint_has_no_per_client_entries(tmp_path):
    s = FederatedRounds(FedAvg(), model(0.0), ["G2"], 1, 1, RoundFiles(tmp_path))
    s.offer(update("G2", 1, model(1.0)))
    s.close()
    with np.load(tmp_path / "checkpoint.npz") as ck:
        assert sorted(ck.files) == ["__history__", "__round__", "__strategy__", *(f"p/{k}" for k in NAMES)]


# --- model.npz --------------------------------------------------------------------------------

def old_save_model(path, spec, params, meta):
    """``save_model`` as it was before per-client models (with the meta's ``format``, which the
    training kernel's model format 2 added)."""
    np.savez(path, __spec__=np.array(json.dumps(spec.to_dict())),
             __meta__=np.array(json.dumps({"format": MODEL_FORMAT, **(meta or {})})),
             **{f"p/{k}": np.asarray(v, dtype=np.float64) for k, v in params.items()})


def test_a_single_model_file_is_byte_for_byte_what_it_was(tmp_path):
    params = {k: np.random.default_rng(3).normal(size=s) for k, s in SPEC.shapes().items()}
    meta = {"rounds": 2, "strategy": "iiwfedavg"}
    old_save_model(tmp_path / "old.npz", SPEC, params, meta)
    save_model(tmp_path / "new.npz", SPEC, params, meta)
    save_model(tmp_path / "set.npz", SPEC, params, meta, ModelSet(params))
    old = hashlib.sha256((tmp_path / "old.npz").read_bytes()).hexdigest()
    assert hashlib.sha256((tmp_path / "new.npz").read_bytes()).hexdigest() == old
    assert hashlib.sha256((tmp_path / "set.npz").read_bytes()).hexdigest() == old
    spec, models, got_meta = load_model_set(tmp_path / "old.npz")  # an old file reads as one global model
    assert spec == SPEC and not models.per_client and got_meta == {"format": MODEL_FORMAT, **meta}


def test_model_file_round_trip_with_per_client_models(tmp_path):
    group_a, group_b = model(1.0), model(2.0)
    ms = ModelSet.of_clients(model(1.5), {"G2": group_a, "G3": group_b, "G4": group_a})
    assert ms.models == (group_a, group_b) and ms.assign == {"G2": 0, "G3": 1, "G4": 0}
    save_model(tmp_path / "m.npz", SPEC, ms.params, {"rounds": 1, "strategy": "coherent"}, ms)
    spec, back, meta = load_model_set(tmp_path / "m.npz")
    assert back.assign == ms.assign and len(back.models) == 2 and meta["strategy"] == "coherent"
    for c in ("G2", "G3", "G4", "G5"):
        assert all(np.array_equal(back.for_client(c)[k], ms.for_client(c)[k]) for k in NAMES)
    assert np.all(load_model(tmp_path / "m.npz")[1]["layers.0.coeffs"] == 1.5)  # the global model as before
    # a damaged per-client model is refused with the reason
    bad = ModelSet(model(1.0), ({"layers.0.coeffs": np.zeros((4, 3, 3))},), {"G2": 0})
    save_model(tmp_path / "bad.npz", SPEC, bad.params, {}, bad)
    with pytest.raises(ValueError, match="model 0: parameter names"):
        load_model_set(tmp_path / "bad.npz")


# --- the wire and the agents that take a model set --------------------------------------------

def body_with(models, assign, **extra):
    return {"round": 2, "params": model(0.0), "done": 0, "models": models, "assign": assign, **extra}


def encode(body, kind="fl_global"):
    return wire.encode(kind, "aggregator", 1, 0, None, body)


def reason(payload, gens=GENS):
    with pytest.raises(wire.DecodeError) as e:
        wire.decode(payload, kinds_for_topic("fl/global"), gens)
    return e.value.reason


def test_a_model_set_travels_and_comes_back_equal():
    msg = wire.decode(encode(body_with([model(1.0), model(2.0)], {"G2": 0, "G3": 1})), kinds_for_topic("fl/global"), GENS)
    assert msg.body["assign"] == {"G2": 0, "G3": 1}
    assert np.all(msg.body["models"][1]["layers.1.coeffs"] == 2.0)
    up = wire.decode(wire.encode("fl_update", "agent/G2", 1, 0, None, {"gen": "G2", "round": 1, "params": model(1.0),
                                                                       "n_samples": 5, "loss": 0.1,
                                                                       "personal": model(3.0)}),
                     kinds_for_topic("fl/update/G2"), GENS)
    assert np.all(up.body["personal"]["layers.0.coeffs"] == 3.0)
    # without the new fields the message is the old one, byte for byte
    plain = {"round": 2, "params": model(0.0), "done": 0}
    assert encode(plain) == msgpack.packb({"v": 1, "kind": "fl_global", "src": "aggregator", "seq": 1, "step": 0,
                                           "t": None, "body": plain}, use_bin_type=True, default=wire._default)


def test_hostile_model_sets_are_decode_errors():
    assert reason(encode(body_with([model(1.0)], {"G42": 0}))) == "bad_value"  # not a generator of the run
    assert reason(encode(body_with([model(1.0)], {"G2": 1}))) == "bad_value"  # no model 1
    assert reason(encode(body_with([model(1.0)], {"G2": -1}))) == "wrong_type"
    nan = model(1.0)
    nan["layers.1.coeffs"][0, 0, 0] = np.nan
    assert reason(encode(body_with([nan], {"G2": 0}))) == "not_finite"
    only_models = {"round": 2, "params": model(0.0), "done": 0, "models": [model(1.0)]}
    assert reason(encode(only_models)) == "bad_body"  # models without assign
    assert reason(encode(body_with([], {}))) == "wrong_type"
    assert reason(encode(body_with([model(1.0)] * 300, {"G2": 0}))) in ("wrong_type", "oversize")


def test_agents_refuse_a_model_set_of_the_wrong_shape_or_clients_and_take_their_entry():
    sc = parse_scenario({"name": "x", "training": {"hidden": [3], "degree": 2}, "deployment": {"default": "nn"},
                         "federation": {"strategy": "fedper", "clients": ["G2", "G3"]}})
    fetch = ModelFetch(sc, "G3")
    wrong_shape = body_with([{"layers.0.coeffs": np.zeros((4, 3, 3)), "layers.1.coeffs": np.zeros((2, 1, 3))}], {"G3": 0})
    assert not fetch.take(wrong_shape) and "layers.1.coeffs has shape" in fetch.model_problem
    assert not fetch.take(body_with([model(1.0)], {"G3": 4})) and fetch.policy is None  # no such entry (in-process, undecoded)
    assert fetch.take(body_with([model(0.0), model(0.01)], {"G2": 0, "G3": 1})) and fetch.entry == 1
    assert fetch.policy.p_a_hat(0.0, 0.0, 0.0, 0.0) == pytest.approx(ModelFetchProbe.value(model(0.01)))
    g2 = ModelFetch(sc, "G4")  # not in the assignment: the global model
    assert g2.take(body_with([model(0.01)], {"G2": 0})) and g2.entry == -1


class ModelFetchProbe:
    @staticmethod
    def value(params) -> float:
        from fedgrid.agents.policy import LearnedPolicy

        return LearnedPolicy(SPEC, params).p_a_hat(0.0, 0.0, 0.0, 0.0)


def test_every_registered_strategy_declares_its_parameters_and_builds_from_a_context():
    from fedgrid.plant.network import load_ieee39
    from fedgrid.server.strategies import Context

    case = load_ieee39()
    ctx = Context(tuple(case.gen_names[1:]), {g: float(h) for g, h in zip(case.gen_names, case.inertia_s)}, case)
    for name, cls in REGISTRY.items():
        assert cls.summary and all(p.doc for p in cls.parameters.values()), name
        assert isinstance(make_strategy(name, ctx), cls)


def test_coherent_groups_the_clients_by_the_slow_coherency_areas_of_the_case():
    from fedgrid.plant.coherency import slow_coherency_areas
    from fedgrid.plant.network import load_ieee39
    from fedgrid.server.strategies import Context

    case = load_ieee39()
    clients = tuple(f"G{i}" for i in range(2, 11))
    ctx = Context(clients, {g: float(h) for g, h in zip(case.gen_names, case.inertia_s)}, case)
    s = make_strategy("coherent", ctx)  # 3 areas: G1 alone, two groups of agents
    areas = slow_coherency_areas(case, 3)
    assert s.groups == {g: areas[g] for g in clients} and len(set(s.groups.values())) == 2
    ups = [update(g, 1, model(float(i))) for i, g in enumerate(clients)]
    out, _ = s.aggregate_models(ups, ModelSet(model(0.0)))
    for g in clients:  # each client runs the mean of its area's models
        mates = [i for i, c in enumerate(clients) if s.groups[c] == s.groups[g]]
        assert out.for_client(g)["layers.0.coeffs"].flat[0] == pytest.approx(np.mean(mates))
    with pytest.raises(ValueError):
        make_strategy("coherent", ctx, {"areas": 11})  # more areas than machines: one line at validation


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_model_sets_raise_only_decode_errors(data):
    raw = msgpack.unpackb(encode(body_with([model(1.0), model(2.0)], {"G2": 0, "G3": 1})))
    junk = data.draw(st.one_of(st.none(), st.integers(-3, 300), st.text(max_size=4), st.lists(st.integers(-2, 2), max_size=3),
                               st.dictionaries(st.text(max_size=4), st.integers(-2, 3), max_size=3),
                               st.dictionaries(st.sampled_from(GENS + ("G0", "x")), st.integers(-1, 3), max_size=4)))
    where = data.draw(st.sampled_from(["models", "assign", "models0", "assign_key"]))
    if where == "models0":
        raw["body"]["models"][0] = junk
    elif where == "assign_key":
        raw["body"]["assign"] = {str(junk)[:8]: 0}
    else:
        raw["body"][where] = junk
    try:
        msg = wire.decode(msgpack.packb(raw, use_bin_type=True), kinds_for_topic("fl/global"), GENS)
    except wire.DecodeError:
        return
    ModelSet(msg.body["params"], tuple(msg.body["models"]), msg.body["assign"])  # what decodes is a valid set


def test_an_fl_client_counts_a_bad_model_set_and_does_not_train():
    from fedgrid.agents.features import LocalData
    from fedgrid.agents.roles.fl_client import FLClientRole
    from fedgrid.testbed.contracts.wire import Message

    sc = parse_scenario({"name": "x", "training": {"hidden": [3], "degree": 2}, "deployment": {"default": "nn"},
                         "federation": {"strategy": "fedper", "clients": ["G2", "G3"]}})
    z = np.zeros(4)
    role = FLClientRole("G2", sc, LocalData(z, z, z, z, z))
    cases = [(body_with([model(1.0)], {"G9": 0}), "not clients of the federation"),
             (body_with([{"layers.0.coeffs": np.zeros((4, 3, 3))}], {"G2": 0}), "model 0: parameter names"),
             (body_with([model(1.0)], {"G2": 3}), "malformed model set")]
    for i, (body, why) in enumerate(cases):
        assert role.handle("fl/global", Message("fl_global", "aggregator", 1, 0, None, body), 0.0) == []
        assert role.rejected == i + 1 and why in role.problem and role.trained_round == 0


def test_the_aggregator_serves_every_model_in_execution(tmp_path):
    from fedgrid.server.roles.model_server import ModelServer

    sc = parse_scenario({"name": "x", "training": {"hidden": [3], "degree": 2}, "deployment": {"default": "nn"},
                         "federation": {"strategy": "fedper", "clients": ["G2", "G3"]}})
    ms = ModelSet.of_clients(model(0.5), {"G2": model(1.0), "G3": model(2.0)})
    save_model(tmp_path / "model.npz", SPEC, ms.params, {"rounds": 2, "strategy": "fedper"}, ms)
    (out,) = ModelServer(sc, tmp_path).answer("fl/model")
    msg = wire.decode(wire.encode(out.kind, "aggregator", 1, out.step, None, out.body), kinds_for_topic("fl/model"), GENS)
    assert msg.body["assign"] == {"G2": 0, "G3": 1} and np.all(msg.body["models"][1]["layers.0.coeffs"] == 2.0)
    fetch = ModelFetch(sc, "G3")
    assert fetch.take(msg.body) and fetch.entry == 1 and "its own model (entry 1" in fetch.describe()


def test_metrics_name_the_model_each_agent_ran_only_when_some_ran_its_own():
    from fedgrid.testbed.runs.run_metrics import deployed_models

    stats = {"agent/G3": {"mode": "nn", "model_entry": 1}, "agent/G2": {"mode": "nn", "model_entry": 0},
             "agent/G5": {"mode": "nn", "model_entry": -1}, "train/agent/G2": {"model_entry": 0}, "plant": {"step": 3},
             "aggregator": {"models": 2}}
    assert list(deployed_models(stats, GENS).items()) == [("G2", 0), ("G3", 1), ("G5", -1)]  # in the case's order
    assert deployed_models({"agent/G2": {"mode": "nn", "model_entry": -1}}, GENS) == {}  # one global model: no key


def test_an_fl_client_takes_the_work_ahead_result_for_its_own_entry_and_sends_the_personal_model():
    from fedgrid.agents.features import LocalData
    from fedgrid.agents.roles.fl_client import FLClientRole
    from fedgrid.agents.training import ditto_update, local_update
    from fedgrid.testbed.contracts.wire import Message

    z = np.zeros(4)
    for strategy, fn in (("fedper", local_update), ("ditto", ditto_update)):
        sc = parse_scenario({"name": "x", "training": {"hidden": [3], "degree": 2}, "deployment": {"default": "nn"},
                             "federation": {"strategy": strategy, "clients": ["G2", "G3"]}})
        role = FLClientRole("G3", sc, LocalData(z, z, z, z, z))
        msg = Message("fl_global", "aggregator", 1, 0, None, body_with([model(1.0), model(2.0)], {"G2": 0, "G3": 1}))
        job_fn, args = role.work("fl/global", msg)
        assert job_fn is fn
        if strategy == "ditto":  # the global model to aggregate, its own entry as the personal start
            assert args[4] is msg.body["params"] and args[5] is msg.body["models"][1] and args[6] == 1.0
        else:  # trains from its own entry
            assert args[4] is msg.body["models"][1]
        done = (model(7.0), 0.25, 0.0) + ((model(8.0),) if strategy == "ditto" else ())
        role.take_work(msg, done)  # what a pool worker computed for this message: handle takes it, trains nothing
        (out,) = role.handle("fl/global", msg, 0.0)
        assert out.body["params"]["layers.0.coeffs"].flat[0] == 7.0 and out.body["loss"] == 0.25
        assert ("personal" in out.body) == (strategy == "ditto") and role.model_entry == 1
        if strategy == "ditto":
            assert out.body["personal"]["layers.1.coeffs"].flat[0] == 8.0


class Unbuildable(Strategy):
    """A strategy whose construction fails for the case."""

    name = "unbuildable"
    summary = "refuses every case"

    @classmethod
    def from_context(cls, context, **params):
        raise ValueError("no grouping of\n these clients")


def test_a_strategy_that_cannot_be_built_for_the_case_is_one_validation_line():
    from fedgrid.testbed.contracts.scenario import ScenarioError

    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "x", "training": {}, "deployment": {"default": "nn"},
                        "federation": {"strategy": f"{__name__}:Unbuildable"}})
    assert (f"federation.strategy_params: expected parameters the strategy accepts for this case and these clients, "
            f"found {__name__}:Unbuildable: no grouping of these clients") in str(e.value)


def test_coherent_with_more_areas_than_machines_is_one_validation_line():
    from fedgrid.testbed.contracts.scenario import ScenarioError

    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "x", "training": {}, "deployment": {"default": "nn"},
                        "federation": {"strategy": "coherent", "strategy_params": {"areas": 11}}})
    lines = [line for line in str(e.value).splitlines() if "federation.strategy_params" in line]
    assert len(lines) == 1 and "found coherent: " in lines[0]
