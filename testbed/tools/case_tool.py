"""``testbed case``: bring a case in (``import``: PSS/E ``.raw`` + ``.dyr``, MATPOWER ``.m`` +
``.dyr``, written as a case folder ``grid.case`` can name) and list the shipped ones
(``list``). Pure: ``import_folder`` converts and checks, ``*_text`` format."""

from __future__ import annotations

from pathlib import Path

from fedgrid.plant.faults import FAULTS_FILE
from fedgrid.plant.importers.fault_library import write_fault_library
from fedgrid.plant.importers.folder import convert, power_flow_check
from fedgrid.plant.network import SHIPPED_CASES, load_case
from fedgrid.testbed.contracts.scenario.case_checks import default_reference


def import_folder(paths: list[Path], out: Path, faults: int = 5) -> dict:
    """Convert ``paths`` into the case folder ``out`` (CaseError, one line, when they cannot
    be), give it a fault library by the heaviest-line rule (``faults`` contingencies) unless
    it has one, and check it: what ``import_text`` prints."""
    tables = convert(paths, out)
    written = not (out / FAULTS_FILE).exists() and faults > 0
    if written:
        write_fault_library(out, faults)
    case = load_case(out)
    return {"out": out, "buses": case.n_bus, "machines": case.n_gen, "branches": len(case.f_bus),
            "warnings": list(tables.warnings), "check": power_flow_check(out), "reference": default_reference(case),
            "faults": case.faults, "faults_written": written}


def import_text(r: dict) -> str:
    c = r["check"]
    lines = [f"case folder {r['out']}: {r['buses']} buses, {r['machines']} machines, {r['branches']} branches",
             f"power flow: {c['iterations']} iterations, against the source's solution max |dVm| {c['dvm']:.2g} pu "
             f"(bus {c['dvm_bus']}), max |dVa| {c['dva_deg']:.2g} deg (bus {c['dva_bus']}); losses {c['losses_mw']:.1f} MW",
             f"reference machine (largest H): {r['reference']}"]
    lib = ", ".join(f"{n} bus {s.bus} trip {';'.join(f'{a}-{b}' for a, b in s.trip)}" for n, s in r["faults"].items())
    lines.append(("fault library (heaviest-loaded lines, written to faults.csv): " if r["faults_written"]
                  else "fault library: ") + (lib or "none"))
    lines += [f"warning: {w}" for w in r["warnings"]]
    return "\n".join(lines)


def shipped_text() -> str:
    """The shipped cases: name, buses, machines, faults, reference."""
    rows = ["| case | buses | machines | faults | reference |", "| --- | --- | --- | --- | --- |"]
    for name in SHIPPED_CASES:
        case = load_case(name)
        rows.append(f"| {name} | {case.n_bus} | {case.n_gen} | {', '.join(case.faults) or '-'} | {default_reference(case)} |")
    return "\n".join(rows)
