"""The documentation: the scenario reference (docs/scenarios.md) names every key of the schema
with the schema's default and unit; the README's set-up commands name files that exist;
every relative link of README.md and docs/*.md points at an existing file and heading."""

import re
from pathlib import Path

from fedgrid.plant.network import load_ieee39
from fedgrid.testbed.contracts.scenario import (
    ADVERSARY_FIELDS,
    BALANCE_FIELDS,
    ESS_RATING_FIELDS,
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

README = ROOT / "README.md"
SCENARIO_REFERENCE = ROOT / "docs" / "scenarios.md"


def test_the_scenario_reference_documents_every_scenario_key():
    reference = SCENARIO_REFERENCE.read_text()
    keys = [f"plant.{k}" for k in PLANT_FIELDS] + [f"grid.fault.{k}" for k in fault_fields(load_ieee39())]
    keys += [f"runtime.{k}" for k in RUNTIME_FIELDS]
    keys += [f"training.{k}" for k in TRAINING_FIELDS] + [f"federation.{k}" for k in FEDERATION_FIELDS]
    keys += [f"training.balance.{k}" for k in BALANCE_FIELDS]
    keys += [f"network[].{k}" for k in NETWORK_FIELDS] + [f"outages[].{k}" for k in OUTAGE_FIELDS]
    keys += [f"ess.{k}" for k in ESS_RATING_FIELDS] + ["ess", "ess.G1"]
    keys += [f"adversaries[].{k}" for k in ADVERSARY_FIELDS]
    keys += ["deployment.default", "deployment.G1", "grid.events[].t", "grid.events[].kind", "name", "seed"]
    missing = [k for k in keys if f"`{k}`" not in reference]
    assert not missing


def test_readme_setup_commands_use_existing_files():
    readme = README.read_text()
    assert 'pip install -e ".[test]" && pytest' in readme
    assert "pip install -e . && testbed up scenarios/f2_full_decentral.yaml" in readme
    assert (ROOT / "scenarios/f2_full_decentral.yaml").exists()
    assert "(docs/scenarios.md" in readme and "(docs/results.md" in readme  # the front door links to them


def reference_rows() -> dict[str, tuple[str, str]]:
    """``key -> (unit, default)`` from the scenario reference's key table."""
    rows = {}
    for line in SCENARIO_REFERENCE.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and cells[0].startswith("`") and cells[0].endswith("`") and cells[0].count("`") == 2:
            rows[cells[0].strip("`")] = (cells[1], cells[2])
    return rows


def shown(value) -> str:
    """A default as the reference writes it: YAML, in backticks."""
    if value is REQUIRED:
        return "required"
    if value == "plant":  # a fault's impedance: the plant's default
        return "`plant.fault_impedance`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, tuple):
        return f"`{list(value)}`"
    return f"`{value}`"


def test_the_scenario_reference_states_the_schema_defaults_and_units():
    """The schema tables hold every default and unit once; the reference's table must agree
    (a key whose default depends on other keys says so in words)."""
    rows = reference_rows()
    tables = {"plant": PLANT_FIELDS, "runtime": RUNTIME_FIELDS, "training": TRAINING_FIELDS,
              "federation": FEDERATION_FIELDS, "network[]": NETWORK_FIELDS, "outages[]": OUTAGE_FIELDS,
              "grid.fault": fault_fields(load_ieee39()), "training.balance": BALANCE_FIELDS, "ess": ESS_RATING_FIELDS,
              "adversaries[]": ADVERSARY_FIELDS}
    wrong = []
    for prefix, fields in tables.items():
        for name, f in fields.items():
            unit, default = rows[f"{prefix}.{name}"]
            if f.unit and unit != f.unit:
                wrong.append(f"{prefix}.{name}: unit {unit!r} in docs/scenarios.md, {f.unit!r} in the schema")
            if f.default is not None and default != shown(f.default):
                wrong.append(f"{prefix}.{name}: default {default} in docs/scenarios.md, {shown(f.default)} in the schema")
    assert not wrong, "\n".join(wrong)


FENCE = re.compile(r"^\s*(```|~~~)")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
CODE_SPAN = re.compile(r"`[^`]*`")


def prose_lines(path: Path) -> list[str]:
    """The lines of a markdown file outside fenced code blocks."""
    lines, fenced = [], False
    for line in path.read_text().splitlines():
        if FENCE.match(line):
            fenced = not fenced
        elif not fenced:
            lines.append(line)
    return lines


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    text = heading.strip().lower().replace("`", "")
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a markdown file (repeated headings get -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    out = set()
    for line in prose_lines(path):
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            base = slug(m.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def test_every_relative_link_of_the_docs_resolves():
    docs = [README, *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for doc in docs:
        for line in prose_lines(doc):
            for target in LINK.findall(CODE_SPAN.sub("", line)):
                if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
                    continue
                file, _, anchor = target.partition("#")
                dest = (doc.parent / file).resolve() if file else doc
                if not dest.exists():
                    broken.append(f"{doc.relative_to(ROOT)}: {target}: no file {file}")
                elif anchor and (dest.suffix != ".md" or anchor not in anchors(dest)):
                    broken.append(f"{doc.relative_to(ROOT)}: {target}: no heading #{anchor} in {file or doc.name}")
    assert not broken, "\n".join(broken)


def test_the_link_check_knows_githubs_anchors():
    assert slug("Tables I and IV: inertia weights, hop distances, weight zones") == (
        "tables-i-and-iv-inertia-weights-hop-distances-weight-zones")
    assert slug("CPFL and DPFL on the paper's faults") == "cpfl-and-dpfl-on-the-papers-faults"
    assert slug("With the controllers on from t = 0") == "with-the-controllers-on-from-t--0"
    assert slug("`testbed up` and *run*") == "testbed-up-and-run"
