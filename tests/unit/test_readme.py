"""The README: its scenario reference names every key of the schema with the schema's default and unit; its set-up commands name files that exist."""

from fedgrid.plant.network import load_ieee39
from fedgrid.testbed.contracts.scenario import (
    FEDERATION_FIELDS,
    NETWORK_FIELDS,
    OUTAGE_FIELDS,
    PLANT_FIELDS,
    REQUIRED,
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




def readme_rows() -> dict[str, tuple[str, str]]:
    """``key -> (unit, default)`` from the README's scenario table."""
    rows = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and cells[0].startswith("`") and cells[0].endswith("`") and cells[0].count("`") == 2:
            rows[cells[0].strip("`")] = (cells[1], cells[2])
    return rows


def shown(value) -> str:
    """A default as the README writes it: YAML, in backticks."""
    if value is REQUIRED:
        return "required"
    if value == "plant":  # a fault's impedance: the plant's default
        return "`plant.fault_impedance`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, tuple):
        return f"`{list(value)}`"
    return f"`{value}`"


def test_the_readme_states_the_schema_defaults_and_units():
    """The schema tables hold every default and unit once; the README's table must agree
    (a key whose default depends on other keys says so in words)."""
    rows = readme_rows()
    tables = {"plant": PLANT_FIELDS, "runtime": RUNTIME_FIELDS, "training": TRAINING_FIELDS,
              "federation": FEDERATION_FIELDS, "network[]": NETWORK_FIELDS, "outages[]": OUTAGE_FIELDS,
              "grid.fault": fault_fields(load_ieee39())}
    wrong = []
    for prefix, fields in tables.items():
        for name, f in fields.items():
            unit, default = rows[f"{prefix}.{name}"]
            if f.unit and unit != f.unit:
                wrong.append(f"{prefix}.{name}: unit {unit!r} in the README, {f.unit!r} in the schema")
            if f.default is not None and default != shown(f.default):
                wrong.append(f"{prefix}.{name}: default {default} in the README, {shown(f.default)} in the schema")
    assert not wrong, "\n".join(wrong)
