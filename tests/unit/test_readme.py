"""The README's scenario reference names every key of the schema."""

from fedgrid.plant.network import load_ieee39
from fedgrid.testbed.contracts.scenario import (
    FEDERATION_FIELDS,
    NETWORK_FIELDS,
    OUTAGE_FIELDS,
    PLANT_FIELDS,
    RUNTIME_FIELDS,
    TRAINING_FIELDS,
    fault_fields,
)
from tests.support import ROOT


def test_readme_documents_every_scenario_key():
    readme = (ROOT / "README.md").read_text()
    keys = [f"plant.{k}" for k in PLANT_FIELDS] + [f"grid.fault.{k}" for k in fault_fields(load_ieee39())]
    keys += [f"runtime.{k}" for k in RUNTIME_FIELDS]
    keys += [f"training.{k}" for k in TRAINING_FIELDS] + [f"federation.{k}" for k in FEDERATION_FIELDS]
    keys += [f"network[].{k}" for k in NETWORK_FIELDS] + [f"outages[].{k}" for k in OUTAGE_FIELDS]
    keys += ["deployment.default", "deployment.G1", "grid.events[].t", "grid.events[].kind", "name", "seed"]
    missing = [k for k in keys if f"`{k}`" not in readme]
    assert not missing


def test_readme_setup_commands_use_existing_files():
    readme = (ROOT / "README.md").read_text()
    assert 'pip install -e ".[test]" && pytest' in readme
    assert "pip install -e . && testbed up scenarios/f2_full_decentral.yaml" in readme
    assert (ROOT / "scenarios/f2_full_decentral.yaml").exists()


