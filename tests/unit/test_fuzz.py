"""Fuzzing (hypothesis): every decoder raises only its own error, and every role's message
handler survives random and mutated messages; a message a role rejects changes nothing."""

import copy
import functools
import math

import msgpack
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fedgrid.agents.features import LocalData
from fedgrid.agents.policy import ModelSpec, initial_params
from fedgrid.plant.model import GridModel
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.protocol import kinds_for_topic
from fedgrid.testbed.contracts.scenario import ScenarioError, parse_scenario
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.shells.phase_roles import build_role
from tests.unit.test_wire import VALID

FUZZ = settings(max_examples=120, print_blob=False, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])
SCENARIO = {"name": "fuzz", "plant": {"horizon": 5.0}, "grid": {"fault": "F2"},
            "deployment": {"default": "cpfl", "G4": "nn", "G5": "dpfl"},
            "training": {"horizon": 5.0, "hidden": [4], "degree": 3},
            "federation": {"rounds": 3, "round_timeout_s": 10.0},
            "network": [{"kind": "loss", "link": "center->G3", "p": 0.5, "window": [0.0, 5.0]},
                        {"kind": "loss", "link": "*->aggregator", "p": 0.2, "rounds": [1, 3]}]}
SOURCES = ("plant", "center", "aggregator", "agent/G3", "agent/G4", "agent/G6", "x")


def junk():
    return st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**63 - 1), st.floats(), st.text(max_size=6),
                     st.binary(max_size=8), st.lists(st.integers(-9, 9), max_size=3),
                     st.dictionaries(st.text(max_size=3), st.integers(-9, 9), max_size=3),
                     st.builds(lambda n, v: wire.pack_array(np.full(n, v)), st.integers(0, 12),
                               st.floats(allow_nan=True, allow_infinity=True)))


def retarget(topic: str, gen: str) -> str:
    """The same kind of topic for another generator (pmu/G3 -> pmu/G6)."""
    head, _, tail = topic.partition("/")
    return f"{head}/{gen}" if tail.startswith("G") else topic


@st.composite
def payloads(draw):
    """(topic, payload bytes): a valid message of a random kind, for a random generator, from
    a random sender, then mutated (a field, the envelope, or the bytes) or left valid."""
    topic, kind, body = draw(st.sampled_from(VALID))
    gen = draw(st.sampled_from(["G1", "G3", "G4", "G5", "G6"]))
    topic = retarget(topic, gen)
    body = {k: (gen if k == "gen" else v) for k, v in body.items()}
    env = {"v": 1, "kind": kind, "src": draw(st.sampled_from(SOURCES)), "seq": 1,
           "step": draw(st.one_of(st.none(), st.integers(0, 600))), "t": draw(st.floats(0, 6)),
           "body": {k: (wire.pack_array(v) if isinstance(v, np.ndarray) else v) for k, v in body.items()}}
    if "params" in body:
        env["body"]["params"] = {k: wire.pack_array(v) for k, v in body["params"].items()}
    how = draw(st.sampled_from(["valid", "valid", "valid", "field", "envelope", "bytes"]))
    if how == "field" and env["body"]:
        env["body"][draw(st.sampled_from(sorted(env["body"])))] = draw(junk())
    elif how == "envelope":
        env[draw(st.sampled_from(sorted(env)))] = draw(junk())
    data = msgpack.packb(env, use_bin_type=True)
    if how == "bytes" and data:
        i = draw(st.integers(0, len(data) - 1))
        data = data[:i] + draw(st.binary(max_size=4)) + data[i + 1:]
    return topic, data


# --- decoders ----------------------------------------------------------------------------------

@FUZZ
@given(payloads())
def test_the_wire_decoder_raises_only_decode_errors(case):
    topic, data = case
    try:
        wire.decode(data, kinds_for_topic(topic))
    except wire.DecodeError:
        pass


class Sample:
    key_expr = "tb/r/telemetry/plant"

    def __init__(self, data):
        self.payload = self
        self.data = data

    def to_bytes(self):
        return self.data


@FUZZ
@given(payloads())
def test_the_orchestrator_listeners_ignore_what_they_cannot_read(case):
    from fedgrid.testbed.runs import orchestrator
    from fedgrid.testbed.runs.observer import RunObserver
    from fedgrid.testbed.runs.supervision import Watchdog

    class FakeRun:
        sim_step = None
        current = "execute"
        plant_t = None
        progress = RunObserver()
        watchdog = Watchdog()

    run = FakeRun()
    orchestrator._on_pdc(Sample(case[1]), run)
    assert run.sim_step is None or isinstance(run.sim_step, int)
    telemetry = {}
    orchestrator._on_telemetry(Sample(case[1]), run, telemetry, "tb/r/")


MONITOR_KEYS = ["state", "phase", "t", "horizon", "wall_time", "round", "rounds", "participants", "updates_in",
                "last_loss", "w:G1", "w:G4", "dev:G4", "pu:G4", "src:G4", "wan:G4", "weight:G4", "x"]
stat_values = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**63 - 1),
                        st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=30))


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(["plant", "aggregator", "orchestrator", "agent/G4", ""]),
                          st.dictionaries(st.sampled_from(MONITOR_KEYS), stat_values, max_size=10)), max_size=6),
       st.lists(st.tuples(st.text(max_size=40), st.text(max_size=60), st.one_of(st.none(), st.floats(-1e9, 1e9))), max_size=4))
def test_the_monitor_draws_whatever_wire_valid_telemetry_and_events_it_gets(telemetry, events):
    """Any telemetry the wire lets through (scalars of any kind under any name) and any event:
    the monitor's state takes it and the view draws, without an exception."""
    import io

    from rich.console import Console

    from fedgrid.testbed.tools.monitor import MonitorState, render

    state = MonitorState("fuzz")
    for role, stats in telemetry:
        state.on_telemetry(role, wire.StatsField().check(stats))
    for kind, what, t in events:
        state.on_event(kind, what, t)
    Console(file=io.StringIO(), width=140).print(render(state, now=1e12))  # long after: the silent view too


scenario_values = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-5, 2000), st.floats(), st.text(max_size=8)),
                               lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                               max_leaves=8)


@FUZZ
@given(st.sampled_from(sorted(SCENARIO) + ["outages"]), st.data())
def test_the_scenario_decoder_raises_only_scenario_errors(section, data):
    raw = copy.deepcopy(SCENARIO)
    if section in ("network", "outages") and data.draw(st.booleans()):
        item = {"network": {"kind": "link_down", "link": "G3<->center"},
                "outages": {"process": "center", "action": "kill", "at": 1.0}}[section]
        key = data.draw(st.sampled_from(sorted(item) + ["window", "rounds", "p", "steps", "back_at", "after_round"]))
        item[key] = data.draw(scenario_values)
        raw[section] = [item]
    elif isinstance(raw.get(section), dict) and data.draw(st.booleans()):
        raw[section][data.draw(st.sampled_from(sorted(raw[section]) + ["bogus"]))] = data.draw(scenario_values)
    else:
        raw[section] = data.draw(scenario_values)
    try:
        parse_scenario(raw)
    except ScenarioError:
        pass


# --- role handlers ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def primed(tmp_path_factory):
    """Every role of every phase, brought into its working state (stepping, a round open)."""
    model = GridModel.ieee39()
    sc = parse_scenario(SCENARIO)
    work = tmp_path_factory.mktemp("fuzz")
    rng = np.random.default_rng(0)
    n = 200
    data = LocalData(rng.normal(size=n), rng.normal(size=n), rng.normal(size=n), np.arange(n) * 0.01, rng.normal(size=n))
    for g in sc.federation.clients:
        from fedgrid.testbed.contracts.rundir import data_path

        path = data_path(work, g)
        path.parent.mkdir(parents=True, exist_ok=True)
        data.save(path)
    roles = {}
    plant = build_role("plant", sc, model)
    plant.start(0.0)
    for name in sorted(plant.peers.expected):
        plant.on_message(f"ctl/ready/{name}", Message("ready", name, 1, None, None, {"role": name}), 0.0)
    assert plant.state == "stepping"
    roles["plant"] = plant
    collect = build_role("plant", sc, model, phase="collect")
    collect.start(0.0)
    for name in sorted(collect.peers.expected):
        collect.on_message(f"ctl/ready/{name}", Message("ready", name, 1, None, None, {"role": name}), 0.0)
    roles["collect plant"] = collect
    center = build_role("center", sc, model)
    pdc = VALID[1][2]
    for k in range(3):
        center.on_message("pdc", Message("pdc", "plant", k, k, k * 0.01, pdc), 0.0)
    roles["center"] = center
    params = initial_params(ModelSpec.from_training(sc.training), 0)
    for g in ("G3", "G4", "G5"):
        agent = build_role(f"agent/{g}", sc, model)
        agent.start(0.0)
        agent.on_message("fl/model", Message("fl_global", "aggregator", 1, 0, None, {"round": 3, "params": params, "done": 1}), 0.0)
        for k in range(80):
            agent.on_message(f"pmu/{g}", Message("pmu", "plant", k, k, k * 0.01, {"gen": g, "delta": 0.1, "omega": 0.01,
                                                                                  "topo": 0}), 0.0)
        roles[f"agent/{g}"] = agent
    roles["recording agent"] = build_role("agent/G6", sc, model, phase="collect")
    agg = build_role("aggregator", sc, model, phase="train", workdir=work)
    agg.start(0.0)
    roles["aggregator"] = agg
    client = build_role("agent/G3", sc, model, phase="train", workdir=work)
    client.start(0.0)
    roles["fl client"] = client
    return roles


# counters, logs and diagnostics of what was turned away (also the round's record of rejected
# updates), the link ledger (it counts what the network delivered, including what the role
# then rejects) and its memo of pure fates
# counters and logs of what was rejected, and GridModel's memo of the coupling per topology
# (a message rejected after its topology was looked up leaves that memo filled: same model)
EXCLUDED = {"rejected", "notes", "late_actions", "problem", "model_problem", "links", "_cmd_fates", "_cache"}


def same(a, b, depth=0) -> bool:
    if depth > 6:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape and \
            np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    if isinstance(a, torch.nn.Module):
        return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k], depth + 1) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y, depth + 1) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if hasattr(a, "__dict__") and not callable(a):  # an object inside the role: its own rejection log aside too
        return type(a) is type(b) and same(state(a), state(b), depth + 1)
    try:
        return bool(a == b)
    except Exception:
        return True


def state(role) -> dict:
    """What an object holds, without its counters of rejections and its memos (``EXCLUDED``,
    and ``functools.cached_property`` values, e.g. a case's index of its circuits: computed on
    first use, the same whenever computed)."""
    return {k: v for k, v in vars(role).items()
            if k not in EXCLUDED and not isinstance(getattr(type(role), k, None), functools.cached_property)}


@pytest.mark.parametrize("name", ["plant", "collect plant", "center", "agent/G3", "agent/G4", "agent/G5",
                                  "recording agent", "aggregator", "fl client"])
@settings(FUZZ, max_examples=250)
@given(case=payloads())
def test_role_handlers_survive_fuzz_and_rejections_change_nothing(primed, name, case):
    topic, data = case
    try:
        msg = wire.decode(data, kinds_for_topic(topic))
    except wire.DecodeError:
        return  # the shell rejects it: the role never sees it
    role = copy.deepcopy(primed[name])
    before, rejected = copy.deepcopy(state(role)), role.rejected
    role.on_message(topic, msg, 1.0)  # must not raise
    if role.rejected > rejected:
        after = state(role)
        changed = [k for k in before if not same(before[k], after.get(k))]
        assert not changed, f"{name} rejected {msg.kind} on {topic} but changed {changed}"
