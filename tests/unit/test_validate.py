"""The scenario schema: wrong inputs fail with the field path; defaults; any input gives a
scenario or a ScenarioError."""

import copy

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fedgrid.testbed.contracts.scenario import ScenarioError, load_scenario, parse_scenario
from tests.support import SCENARIOS

GOOD = {"name": "ok", "plant": {"dt": 0.01, "horizon": 10.0}, "grid": {"fault": "F2"},
        "deployment": {"default": "dpfl"}}


def mutate(path, value):
    d = copy.deepcopy(GOOD)
    node = d
    for key in path[:-1]:
        node = node.setdefault(key, {})
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


DELETE = object()

# (what is wrong, scenario, field path the message must name)
BAD = [
    ("wrong type", mutate(("plant", "dt"), "fast"), "plant.dt"),
    ("negative dt", mutate(("plant", "dt"), -0.01), "plant.dt"),
    ("unknown top-level key", {**GOOD, "plnat": {}}, "plnat"),
    ("unknown nested key", mutate(("plant", "dampng"), 0.1), "plant.dampng"),
    ("unknown bus", mutate(("grid", "fault"), {"bus": 99, "trip": [[10, 11]]}), "grid.fault.bus"),
    ("line that does not exist", mutate(("grid", "fault"), {"bus": 11, "trip": [[11, 12], [3, 7]]}), "grid.fault.trip[1]"),
    ("clear before fault", mutate(("grid", "fault"), {"name": "F2", "t_fault": 0.8, "t_clear": 0.6}), "grid.fault.t_clear"),
    ("unknown fault name", mutate(("grid", "fault"), "F9"), "grid.fault.name"),
    ("unknown control mode", mutate(("deployment", "G4"), "pid"), "deployment.G4"),
    ("unknown generator", mutate(("deployment", "G11"), "cpfl"), "deployment.G11"),
    ("missing name", {k: v for k, v in GOOD.items() if k != "name"}, "name"),
    ("NaN gain", mutate(("plant", "alpha"), float("nan")), "plant.alpha"),
    ("boolean where a number belongs", mutate(("plant", "beta"), True), "plant.beta"),
    ("horizon not a whole number of steps", mutate(("plant", "horizon"), 10.005), "plant.horizon"),
    ("event off the step grid", mutate(("grid", "events"), [{"t": 1.234, "kind": "trip", "lines": [[1, 2]]}]), "grid.events[0].t"),
    ("event after the horizon", mutate(("grid", "events"), [{"t": 11.0, "kind": "trip", "lines": [[1, 2]]}]), "grid.events[0].t"),
    ("clear without a fault", mutate(("grid", "events"), [{"t": 2.0, "kind": "clear", "bus": 5}]), "grid.events[0]"),
    ("unknown event kind", mutate(("grid", "events"), [{"t": 2.0, "kind": "explode"}]), "grid.events[0].kind"),
    ("trip of an open line", mutate(("grid", "events"), [{"t": 2.0, "kind": "trip", "lines": [[10, 11]]}]), "grid.events[0].lines"),
    ("islanding trip", mutate(("grid", "events"), [{"t": 2.0, "kind": "trip", "lines": [[30, 2]]}]), "grid.events[0].lines"),
    ("bad fault impedance", mutate(("plant", "fault_impedance"), [-1, 0]), "plant.fault_impedance"),
    ("bad setpoint rule", mutate(("plant", "setpoint"), "later"), "plant.setpoint"),
    ("not a mapping", ["a", "list"], "(top level)"),
    ("nn without a model", mutate(("deployment", "default"), "nn"), "deployment.default"),
    ("nn fallback without a model", mutate(("runtime", "fallback"), "nn"), "runtime.fallback"),
    ("federation without training", {**GOOD, "federation": {"rounds": 3}}, "training"),
    ("unknown strategy", {**GOOD, "training": {}, "federation": {"strategy": "fedsgd"}}, "federation.strategy"),
    ("zero rounds", {**GOOD, "training": {}, "federation": {"rounds": 0}}, "federation.rounds"),
    ("G1 as a client", {**GOOD, "training": {}, "federation": {"clients": ["G1", "G2"]}}, "federation.clients"),
    ("more participants than clients", {**GOOD, "training": {}, "federation": {"clients": ["G2", "G3"], "min_participants": 3}},
     "federation.min_participants"),
    ("empty hidden layers", {**GOOD, "training": {"hidden": []}}, "training.hidden"),
    ("rocof not a boolean", {**GOOD, "training": {"rocof": "yes"}}, "training.rocof"),
    ("NaN learning rate", {**GOOD, "training": {"learning_rate": float("nan")}}, "training.learning_rate"),
    ("unknown training fault", {**GOOD, "training": {"fault": "F7"}}, "training.fault.name"),
    ("training fault after its horizon", {**GOOD, "training": {"horizon": 0.6}}, "training.fault.t_clear"),
    ("unknown training key", {**GOOD, "training": {"epoch": 3}}, "training.epoch"),
    ("G1 under nn", {**GOOD, "training": {}, "deployment": {"G1": "nn"}}, "deployment.G1"),
    ("unknown link fault", {**GOOD, "network": [{"kind": "blackhole", "link": "G3<->center"}]}, "network[0].kind"),
    ("unknown endpoint", {**GOOD, "network": [{"kind": "link_down", "link": "G3<->pdc"}]}, "network[0].link"),
    ("not a link", {**GOOD, "network": [{"kind": "link_down", "link": "G3"}]}, "network[0].link"),
    ("WAN fault on the field wiring", {**GOOD, "network": [{"kind": "link_down", "link": "plant->G3"}]}, "network[0].link"),
    ("loss without p", {**GOOD, "network": [{"kind": "loss", "link": "G3<->center"}]}, "network[0].p"),
    ("p above 1", {**GOOD, "network": [{"kind": "loss", "link": "G3<->center", "p": 1.5}]}, "network[0].p"),
    ("latency without steps", {**GOOD, "network": [{"kind": "latency", "link": "G3->center"}]}, "network[0].steps"),
    ("latency in ms on the lockstep clock", {**GOOD, "network": [{"kind": "latency", "link": "G3->center", "ms": 50}]},
     "network[0].ms"),
    ("latency with both steps and ms", {**GOOD, "runtime": {"clock": "realtime"},
                                        "network": [{"kind": "latency", "link": "G3->center", "steps": 2, "ms": 50}]},
     "network[0].ms"),
    ("ms on a loss", {**GOOD, "runtime": {"clock": "realtime"}, "network": [{"kind": "loss", "link": "G3->center", "p": 0.1, "ms": 5}]},
     "network[0].ms"),
    ("empty window", {**GOOD, "network": [{"kind": "link_down", "link": "G3<->center", "window": [5, 5]}]}, "network[0].window"),
    ("window after the horizon", {**GOOD, "network": [{"kind": "link_down", "link": "G3<->center", "window": [20, 30]}]},
     "network[0].window"),
    ("rounds on a control link", {**GOOD, "network": [{"kind": "link_down", "link": "G3<->center", "rounds": [1, 2]}]},
     "network[0].rounds"),
    ("window on an FL link", {**GOOD, "network": [{"kind": "link_down", "link": "*<->aggregator", "window": [1, 2]}]},
     "network[0].window"),
    ("latency on an FL link", {**GOOD, "training": {}, "network": [{"kind": "latency", "link": "G3->aggregator", "steps": 2}]},
     "network[0].kind"),
    ("field fault without gen", {**GOOD, "network": [{"kind": "pmu_loss", "p": 0.1}]}, "network[0].gen"),
    ("network not a list", {**GOOD, "network": {"kind": "loss"}}, "network"),
    ("outage of the plant", {**GOOD, "outages": [{"process": "plant", "action": "kill", "at": 1.0}]}, "outages[0].process"),
    ("outage without a time", {**GOOD, "outages": [{"process": "center", "action": "kill"}]}, "outages[0]"),
    ("outage after the horizon", {**GOOD, "outages": [{"process": "center", "action": "kill", "at": 10.0}]}, "outages[0].at"),
    ("back before the outage", {**GOOD, "outages": [{"process": "center", "action": "kill", "at": 5.0, "back_at": 2.0}]},
     "outages[0].back_at"),
    ("training outage without training", {**GOOD, "outages": [{"process": "aggregator", "action": "kill", "after_round": 2,
                                                               "back_after_s": 1.0}]}, "outages[0].after_round"),
    ("aggregator killed for good in training", {**GOOD, "training": {}, "outages": [{"process": "aggregator", "action": "kill",
                                                                                     "after_round": 2}]},
     "outages[0].back_after_s"),
    ("unknown outage action", {**GOOD, "outages": [{"process": "center", "action": "reboot", "at": 1.0}]}, "outages[0].action"),
]


@pytest.mark.parametrize("ms,speed,steps", [(50, 1.0, 5), (10, 1.0, 1), (1, 1.0, 1), (15, 1.0, 2), (50, 4.0, 20), (30, 0.5, 2)])
def test_latency_in_ms_on_the_realtime_clock_becomes_whole_steps(ms, speed, steps):
    """Each step lasts dt / speed of wall time; a message that misses a slot waits for the next."""
    sc = parse_scenario({**GOOD, "runtime": {"clock": "realtime", "speed": speed},
                         "network": [{"kind": "latency", "link": "G3->center", "ms": ms},
                                     {"kind": "jitter", "link": "G4->center", "ms": ms}]})
    assert [(f.kind, f.steps) for f in sc.network] == [("latency", steps), ("jitter", steps)]


def test_a_training_section_fills_its_defaults():
    sc = parse_scenario({**GOOD, "training": {}, "deployment": {"default": "nn"}})
    tr, fed = sc.training, sc.federation
    assert (tr.fault.name, tr.horizon, tr.rocof, tr.widths, tr.degree) == ("F1", 1000.0, True, (4, 32, 16, 1), 4)
    assert (fed.strategy, fed.rounds, fed.clients, fed.min_participants) == ("iiwfedavg", 20, tuple(f"G{i}" for i in range(2, 11)), 5)
    assert sc.runtime.fallback == "nn"
    assert parse_scenario(sc.to_dict()) == sc
    training_run = sc.training_scenario()
    assert training_run.plant.horizon == 1000.0 and set(training_run.deployment.values()) == {"cpfl"}
    assert training_run.fault.bus == 17 and training_run.training is None


@pytest.mark.parametrize("what,raw,path", BAD, ids=[b[0] for b in BAD])
def test_rejects_with_field_path(what, raw, path):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(raw)
    assert any(p.path == path for p in err.value.problems), [str(p) for p in err.value.problems]
    for p in err.value.problems:
        assert "expected" in str(p) and "found" in str(p)








def test_resolved_scenario_round_trips():
    for path in SCENARIOS.glob("**/*.yaml"):
        if path.parent.name == "experiments":
            continue
        sc = load_scenario(path)
        again = parse_scenario(yaml.safe_load(yaml.safe_dump(sc.to_dict())))
        assert again == sc


scalars = st.one_of(st.none(), st.booleans(), st.integers(-5, 50), st.floats(allow_nan=True), st.text(max_size=5))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=8), c, max_size=3), max_leaves=8)
keys = st.sampled_from(["name", "seed", "plant", "grid", "deployment", "dt", "horizon", "fault", "events", "t",
                        "kind", "bus", "lines", "trip", "t_clear", "default", "G1", "G5", "alpha", "activation"])


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(st.dictionaries(keys, st.one_of(values, st.dictionaries(keys, values, max_size=4)), max_size=6))
def test_any_input_gives_a_scenario_or_a_scenario_error(raw):
    try:
        parse_scenario(raw)
    except ScenarioError as exc:
        assert exc.problems


