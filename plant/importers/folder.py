"""Writing converted case tables as a case folder (``load_case``'s format) with a README
that names the sources, their sha256, the conversion rules, the units, the warnings and a
power-flow check; ``convert`` reads source files and writes the folder in one call."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from fedgrid.plant.atomic_file import write_atomic
from fedgrid.plant.importers.tables import CaseTables, import_case
from fedgrid.plant.network import CaseError, load_case
from fedgrid.plant.powerflow import PowerFlowError, solve_power_flow
from fedgrid.plant.reduction import init_machines

FILES = """| file | content |
| --- | --- |
| `bus.csv` | MATPOWER `mpc.bus`, {n_bus} rows. Columns: `{bus_cols}` |
| `gen.csv` | MATPOWER `mpc.gen`, {n_gen} rows (one machine per bus), in the order of `gen_dynamics.csv`. Columns: `{gen_cols}` |
| `branch.csv` | MATPOWER `mpc.branch`, {n_branch} rows. Columns: `{branch_cols}`; `ckt` numbers the branches of one bus pair 1, 2, ... (parallel circuits) |
| `baseMVA.txt` | system base, `{base}` |
| `gen_dynamics.csv` | classical-model data, one row per machine `G<gen>`. Columns: `gen,bus,H_s,xd_prime_pu` on the system base, `mbase_mva` (sum of the merged machines' MBASE), `units` (source generators merged into it) |
| `machines.csv` | provenance, one row per source machine record (not read by `load_case`): `gen,bus,id,model`, `mbase_mva`, H and x'_d on MBASE, `xd_prime_from` (`X'd` of the record, or GENCLS's `ZSORCE ZX` of the power-flow data), D on MBASE (not used), H and x'_d on the system base, `Pg` MW, `source` (file:line) |
| `source/` | the original source files, unchanged |
"""

UNITS = """- Pd, Qd, Pg, Qg, Qmax, Qmin, Pmax, Pmin: MW / Mvar. Gs, Bs: MW consumed / Mvar injected at V = 1 pu.
- Vm, Vg: pu. Va: degrees. baseKV: kV.
- bus `type`: 1 = PQ, 2 = PV, 3 = reference (slack).
- r, x, b: pu on the system base. `b` is the total line charging, half of it at each end.
- `ratio`: off-nominal tap on the `fbus` side, 0 for a line (tap 1); `angle`: phase shift in degrees. MATPOWER's
  pi model: `Yff = (ys + j b/2)/|t|^2`, `Yft = -ys/conj(t)`, `Ytf = -ys/t`, `Ytt = ys + j b/2`, `t = ratio*exp(j*angle)`.
- The Vm/Va columns in bus.csv are the source's stored power-flow solution.
- `gen_dynamics.csv`: H in s and x'_d in pu, both on the system base (`H_sys = H * MBASE / SBASE`,
  `x'_d,sys = x'_d * SBASE / MBASE`). The swing equation is `(2H/omega_s) d(omega)/dt = Pm - Pe`.
"""

RULES = """- Machines: the classical model, a constant EMF behind x'_d with the rotor's swing equation. GENROU/GENROE and
  GENSAL/GENSAE records keep H and X'd; saliency, subtransient and transient dynamics, saturation, exciters,
  governors and stabilizers are ignored (their records are skipped with one warning per model). GENCLS takes H from
  its record and x'_d from the generator's ZSORCE reactance ZX (as PSS/E does).
- The in-service generators of one bus are merged into one equivalent machine: H summed on the system base,
  x'_d in parallel, P, Q and their limits summed, VS of the first. Exact for the power flow and the network
  the machines see; it assumes the merged machines swing together.
- Generators are numbered G1..Gn in the order of their first power-flow record. Isolated buses (type 4),
  out-of-service branches and generators are dropped; PV buses without an in-service generator become PQ.
"""


def power_flow_check(folder) -> dict:
    """The converted case's power flow against its stored solution: iterations, max |dVm|
    (pu) and |dVa| (deg) with the buses where they occur, losses (MW), and whether the
    machines initialise (|E'| finite)."""
    case = load_case(folder)
    pf = solve_power_flow(case)
    dvm = np.abs(pf.vm - case.vm_stored)
    dva = np.abs(np.rad2deg(pf.va) - case.va_stored_deg)
    machines = init_machines(case, pf)
    return {"iterations": pf.iterations, "dvm": float(dvm.max()), "dvm_bus": int(case.bus_ids[dvm.argmax()]),
            "dva_deg": float(dva.max()), "dva_bus": int(case.bus_ids[dva.argmax()]),
            "losses_mw": pf.losses * case.base_mva, "machines_ok": bool(np.all(np.isfinite(machines.e_internal)))}


def _markdown_table(columns, rows) -> str:
    return "\n".join(["| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
                     + ["| " + " | ".join(str(v) for v in r) + " |" for r in rows])


def readme(tables: CaseTables, check: dict | str, notes: str = "", title: str | None = None) -> str:
    """The README.md of a case folder."""
    heading = title or tables.title or (tables.sources[0].name if tables.sources else "converted case")
    parts = [f"# {heading}\n"]
    if notes:
        parts.append(notes.strip() + "\n")
    parts.append("## Files\n\n" + FILES.format(
        n_bus=len(tables.bus.rows), n_gen=len(tables.gen.rows), n_branch=len(tables.branch.rows),
        bus_cols=",".join(tables.bus.columns), gen_cols=",".join(tables.gen.columns),
        branch_cols=",".join(tables.branch.columns), base=f"{tables.base_mva:g}"))
    parts.append("## Sources\n\n" + _markdown_table(
        ("file", "sha256", "read as"), [(f"`source/{s.name}`", f"`{s.sha256}`", s.role) for s in tables.sources])
        + (f"\n\nSystem base {tables.base_mva:g} MVA" + (f", {tables.frequency_hz:g} Hz" if tables.frequency_hz else "")
           + (f"; title: {tables.title}" if tables.title else "") + ".\n"))
    parts.append("## Units and conventions (MATPOWER's)\n\n" + UNITS)
    parts.append("## Conversion rules\n\n" + RULES + "".join(f"- {r}.\n" for r in tables.rules)
                 + "- The full rules: `fedgrid.plant.importers` (module docstrings of `psse_raw`, `psse_dyr`, "
                   "`matpower`, `tables`).\n")
    m = tables.machines
    rows = [(f"G{r[0]}", r[1], r[2], r[3], f"{r[4]:g}", f"{r[5]:g}", f"{r[6]:g} ({r[7]})", f"{r[9]:.6g}",
             f"{r[10]:.6g}", f"{r[11]:g}") for r in m.rows]
    parts.append("## Machines\n\n" + _markdown_table(
        ("machine", "bus", "ID", "model", "MBASE (MVA)", "H (s, MBASE)", "x'd (pu, MBASE)", "H (s, system)",
         "x'd (pu, system)", "Pg (MW)"), rows) + "\n")
    parts.append("## Warnings of the conversion\n\n" + ("".join(f"- {w}\n" for w in tables.warnings) or "None.\n"))
    if isinstance(check, dict):
        text = (f"This package's Newton-Raphson power flow (`fedgrid.plant.powerflow.solve_power_flow`, no reactive "
                f"limits, as MATPOWER's default) on these tables converges in {check['iterations']} iterations; "
                f"against the stored solution (bus.csv's Vm, Va): max |dVm| = {check['dvm']:.3g} pu (bus "
                f"{check['dvm_bus']}), max |dVa| = {check['dva_deg']:.3g} deg (bus {check['dva_bus']}); losses "
                f"{check['losses_mw']:.3f} MW; the machines initialise "
                f"({'yes' if check['machines_ok'] else 'NO'}).\n")
    else:
        text = f"The power flow of these tables fails: {check}\n"
    parts.append("## Power-flow check\n\n" + text)
    return "\n".join(parts)


def _old_notes(readme_path: Path) -> tuple[str, str | None]:
    """(notes, title) of an existing README.md written here: the text between its title and
    ``## Files`` (nothing when there is no such README)."""
    try:
        text = readme_path.read_text()
    except (OSError, UnicodeDecodeError):
        return "", None
    head, sep, _ = text.partition("\n## Files\n")
    if not sep or not head.startswith("# "):
        return "", None
    title, _, notes = head.partition("\n")
    return notes.strip(), title[2:].strip()


def write_case_folder(tables: CaseTables, out_dir, notes: str | None = None, title: str | None = None,
                      sources=()) -> dict | str:
    """Write ``tables`` as the case folder ``out_dir`` (created), the ``sources`` (paths)
    copied unchanged into ``out_dir/source/``, and its README.md (``notes``: markdown put
    after the title; None keeps the notes and title of the folder's README.md, as when a
    shipped case is regenerated). Returns the power-flow check (a dict, or the failure's
    message)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if notes is None:
        notes, old_title = _old_notes(out / "README.md")
        title = title or old_title
    for name, text in tables.files().items():
        write_atomic(out / name, text)
    for p in sources:
        p = Path(p)
        dest = out / "source" / p.name
        dest.parent.mkdir(exist_ok=True)
        if not (dest.exists() and dest.resolve() == p.resolve()):
            shutil.copyfile(p, dest)
    try:
        check: dict | str = power_flow_check(out)
    except (CaseError, PowerFlowError, np.linalg.LinAlgError) as exc:
        check = " ".join(str(exc).split())
    write_atomic(out / "README.md", readme(tables, check, notes, title))
    return check


def convert(paths, out_dir, notes: str | None = None, title: str | None = None, copy_sources: bool = True) -> CaseTables:
    """Read the source files ``paths`` (a ``.raw`` or ``.m`` and its ``.dyr``) and write them as
    the case folder ``out_dir`` (``notes``, ``title``: see ``write_case_folder``); CaseError
    (one line) when they cannot be converted. A shipped case regenerates in place:
    ``convert([p for p in sorted((folder / "source").iterdir()) if p.suffix in (".raw", ".dyr")], folder)``."""
    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    tables = import_case(paths)
    write_case_folder(tables, out_dir, notes, title, paths if copy_sources else ())
    return tables
