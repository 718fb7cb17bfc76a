"""One registry per extension point: the README's tables, the schema's choices and its
validation messages all come from it."""

import pytest

from fedgrid.server.strategies import REGISTRY, Context, FedAvg, make_strategy, resolve
from fedgrid.testbed.contracts.controllers import CONTROLLERS, FALLBACK_MODES, MODES, REFERENCE_MODES
from fedgrid.testbed.contracts.scenario import FEDERATION_FIELDS, RUNTIME_FIELDS, ScenarioError, parse_scenario
from tests.support import ROOT

README = (ROOT / "README.md").read_text()


def test_the_readme_lists_every_strategy_and_controller_as_the_registries_describe_them():
    for name, cls in REGISTRY.items():
        assert f"| `{name}` | `{cls.__name__}` | {cls.summary} |" in README, name
    for name, c in CONTROLLERS.items():
        assert f"| `{name}` | {c.computed_by} | {c.summary} |" in README, name


def test_the_schema_and_its_messages_read_the_registries():
    assert all(cls.summary in FEDERATION_FIELDS["strategy"].doc for cls in REGISTRY.values())
    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "x", "training": {}, "federation": {"strategy": "geometric_median"}})
    assert "expected one of " + ", ".join(REGISTRY) + ", or module:Class" in str(e.value)
    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "x", "deployment": {"default": "bangbang"}})
    assert " | ".join(MODES) in str(e.value)
    assert set(REFERENCE_MODES) == {"cpfl", "dpfl", "none"} and set(FALLBACK_MODES) == {"dpfl", "none", "nn"}
    assert all(m in RUNTIME_FIELDS["fallback"].doc for m in FALLBACK_MODES)


def test_a_strategy_is_resolved_by_name_or_module_class_and_gets_its_context():
    ctx = Context(("G2", "G3"), {"G2": 3.03, "G3": 3.58, "G4": 2.86})
    assert resolve("fedavg") is FedAvg and resolve("fedgrid.server.strategies.fedavg:FedAvg") is FedAvg
    iiw = make_strategy("iiwfedavg", ctx)
    assert iiw.inertia_s == {"G2": 3.03, "G3": 3.58}  # only the federation's clients
    with pytest.raises(ValueError, match="has no parameter mu"):
        make_strategy("fedavg", ctx, {"mu": 1.0})
