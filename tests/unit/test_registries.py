"""One registry per extension point: the README's tables, the schema's choices and its
validation messages all come from it."""

import pytest

from fedgrid.plant import laws
from fedgrid.server.strategies import REGISTRY, Context, FedAvg, make_strategy, resolve
from fedgrid.testbed.contracts.scenario import FEDERATION_FIELDS, RUNTIME_FIELDS, ScenarioError, parse_scenario
from fedgrid.testbed.contracts.scenario.schema import FALLBACK_MODES, MODES, REFERENCE_MODES
from tests.support import ROOT

README = (ROOT / "README.md").read_text()


def test_the_readme_lists_every_strategy_and_controller_as_the_registries_describe_them():
    for name, cls in REGISTRY.items():
        assert f"| `{name}` | `{cls.__name__}` | {cls.summary} |" in README, name
    table = laws.table(laws.BUILT_IN)
    start = README.index(table[0])
    assert README[start:].splitlines()[:len(table)] == table  # the laws' table, as the registry renders it


def test_the_schema_and_its_messages_read_the_registries():
    assert all(cls.summary in FEDERATION_FIELDS["strategy"].doc for cls in REGISTRY.values())
    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "x", "training": {}, "federation": {"strategy": "geometric_median"}})
    assert "expected one of " + ", ".join(REGISTRY) + ", or module:Class" in str(e.value)
    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "x", "deployment": {"default": "bangbang"}})
    assert "expected one of " + " | ".join(MODES) + ", or module:Class" in str(e.value)
    assert set(REFERENCE_MODES) == {"cpfl", "dpfl", "none"} and set(FALLBACK_MODES) == {"dpfl", "none", "nn"}
    assert all(m in RUNTIME_FIELDS["fallback"].doc for m in FALLBACK_MODES)


def test_a_strategy_is_resolved_by_name_or_module_class_and_gets_its_context():
    ctx = Context(("G2", "G3"), {"G2": 3.03, "G3": 3.58, "G4": 2.86})
    assert resolve("fedavg") is FedAvg and resolve("fedgrid.server.strategies.fedavg:FedAvg") is FedAvg
    iiw = make_strategy("iiwfedavg", ctx)
    assert iiw.inertia_s == {"G2": 3.03, "G3": 3.58}  # only the federation's clients
    with pytest.raises(ValueError, match="has no parameter mu"):
        make_strategy("fedavg", ctx, {"mu": 1.0})


def test_a_law_is_resolved_by_name_or_module_class_and_refused_with_its_reason():
    assert laws.resolve("cpfl") is laws.LAWS["cpfl"] and laws.resolve("fedgrid.plant.laws.dpfl:Dpfl").name == "dpfl"
    droop = laws.resolve("tests.support.fixture_law:Droop")
    assert laws.LAWS["droop"] is droop and laws.source_name(8) == "droop" and laws.source_colour(8) == droop.colour
    assert "| `droop` | 8 | agent |" in "\n".join(laws.table())
    for spec, reason in (("bangbang", "one of cpfl, dpfl, nn, none"), ("nowhere.at_all:Law", "importable module:Class"),
                         ("fedgrid.plant.laws:LAWS", "a subclass of fedgrid.plant.laws.ControlLaw"),
                         ("tests.support.fixture_law:TakesCpflsCode", "a code in 8..127")):
        with pytest.raises(laws.LawError, match=reason):
            laws.resolve(spec)
    x = laws.LocalInputs(0.2, 0.3, 0.0, 1.0, 0.5, 0.005)
    assert laws.LAWS["dpfl"].local(x) == laws.dpfl(0.2, 0.3, 0.5, 0.005) and laws.LAWS["none"].local(x) == 0.0
