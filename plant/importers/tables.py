"""A converted case as plain tables in the case-folder format (``plant/network.py``'s
``COLUMNS``, the layouts of ``plant/data/ieee39/``), and ``import_case``, which reads the
source files (``.m``, ``.raw``, ``.dyr``) and builds them.

Building checks the network the readers give and matches it with its machines:

- buses of type 4 (isolated) are dropped with their loads, shunts and generators (a warning);
  an in-service branch ending at one is a CaseError. Out-of-service branches and generators
  are dropped (a warning counts the branches).
- every in-service generator needs a machine record (same bus, same ID), a PV or slack bus,
  and every slack bus an in-service generator; a PV bus without one becomes PQ (a warning).
- H and x'_d go from the machine base to the system base: H_sys = H * MBASE / SBASE,
  x'_d,sys = x'_d * SBASE / MBASE.
- ``load_case`` takes one machine per bus: the in-service generators of one bus are merged
  into one equivalent machine (H summed on the system base, x'_d in parallel, P, Q and their
  limits summed, MBASE summed, VS of the first; a warning). That is exact for the power flow
  and for the network the machines see, and assumes the merged machines swing together.
- generators are numbered ``gen`` = 1..n in the order of their first generator record (the
  case's names G1..Gn); branches get ``ckt`` 1, 2, ... among the branches of one bus pair.
- each island (connected component of in-service branches) needs a slack bus and a machine.

Every problem is a CaseError with a one-line message; warnings are one-line strings.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

from fedgrid.plant.importers.matpower import read_matpower
from fedgrid.plant.importers.parsed import (
    BRANCH_COLUMNS,
    BUS_COLUMNS,
    GEN_COLUMNS,
    INT_COLUMNS,
    MachineRecord,
    PowerFlowData,
)
from fedgrid.plant.importers.psse_dyr import read_dyr
from fedgrid.plant.importers.psse_raw import read_raw
from fedgrid.plant.network import CaseError, islands

GEN_DYNAMICS_COLUMNS = ("gen", "bus", "H_s", "xd_prime_pu", "mbase_mva", "units")
MACHINE_COLUMNS = ("gen", "bus", "id", "model", "mbase_mva", "H_mbase_s", "xd_prime_mbase_pu", "xd_prime_from",
                   "D_mbase_pu", "H_s", "xd_prime_pu", "Pg", "source")
EXTENSIONS = {".m": "network", ".raw": "network", ".dyr": "dynamics"}


def _value(column: str, v):
    if isinstance(v, str):
        return v
    if column in INT_COLUMNS:
        return int(v)
    return float(v) + 0.0  # no -0.0


@dataclass(frozen=True)
class Table:
    """Rows of values under named columns, as one CSV file holds them."""

    columns: tuple[str, ...]
    rows: tuple[tuple, ...]

    @classmethod
    def of(cls, columns, rows) -> Table:
        columns = tuple(columns)
        return cls(columns, tuple(tuple(_value(c, v) for c, v in zip(columns, r, strict=True)) for r in rows))

    def column(self, name: str) -> list:
        i = self.columns.index(name)
        return [r[i] for r in self.rows]

    def csv(self) -> str:
        """The CSV text: floats as Python writes them (they read back to the same bits)."""
        def cell(v):
            if isinstance(v, str):
                return '"' + v.replace('"', '""') + '"' if any(c in v for c in ',"\n') else v
            return repr(v)
        return "\n".join([",".join(self.columns)] + [",".join(cell(v) for v in r) for r in self.rows]) + "\n"


@dataclass(frozen=True)
class SourceFile:
    name: str
    sha256: str
    role: str  # "network: PSS/E RAW version 32", "dynamics: PSS/E DYR"


@dataclass(frozen=True)
class CaseTables:
    """A converted case: what a case folder holds, and where it came from."""

    base_mva: float
    bus: Table
    branch: Table
    gen: Table
    gen_dynamics: Table
    machines: Table  # one row per machine record used (before merging): provenance, not read by load_case
    warnings: tuple[str, ...]
    rules: tuple[str, ...]
    title: str
    frequency_hz: float | None
    sources: tuple[SourceFile, ...] = ()

    def files(self) -> dict[str, str]:
        """The data files of the case folder: name -> text."""
        base = repr(float(self.base_mva))
        return {"baseMVA.txt": (base[:-2] if base.endswith(".0") else base) + "\n", "bus.csv": self.bus.csv(),
                "branch.csv": self.branch.csv(), "gen.csv": self.gen.csv(),
                "gen_dynamics.csv": self.gen_dynamics.csv(), "machines.csv": self.machines.csv()}


def _listed(items, limit: int = 10) -> str:
    items = list(items)
    return ", ".join(str(i) for i in items[:limit]) + (", ..." if len(items) > limit else "")


def build_tables(network: PowerFlowData, machines: list[MachineRecord], dynamics_name: str = ".dyr",
                 warnings: tuple[str, ...] = ()) -> CaseTables:
    """The case tables of ``network`` with its ``machines`` (from ``dynamics_name``)."""
    base = network.base_mva
    out_warnings = list(network.warnings) + list(warnings)
    rows = {}
    where = {}
    for b in network.buses:
        if b.number in rows:
            raise CaseError(f"{b.where}: bus {b.number} defined twice")
        if b.number <= 0:
            raise CaseError(f"{b.where}: bus number {b.number} is not positive")
        if b.kind not in (1, 2, 3, 4):
            raise CaseError(f"{b.where}: bus {b.number} has type {b.kind} (1, 2, 3 or 4 expected)")
        rows[b.number] = list(b.row)
        where[b.number] = b.where
    if not rows:
        raise CaseError(f"{network.source}: no buses")
    isolated = {n for n, r in rows.items() if r[1] == 4}

    branches, off = [], 0
    for br in network.branches:
        f, t = int(br.row[0]), int(br.row[1])
        for n in (f, t):
            if n not in rows:
                raise CaseError(f"{br.where}: bus {n} is not in the bus data")
        if f == t:
            raise CaseError(f"{br.where}: branch from bus {f} to itself")
        if not br.row[10]:
            off += 1
            continue
        if f in isolated or t in isolated:
            raise CaseError(f"{br.where}: in-service branch {f}-{t} ends at an isolated bus (type 4)")
        branches.append(br)
    if off:
        out_warnings.append(f"{network.source}: {off} out-of-service branches dropped")

    gens = []
    for g in network.generators:
        if g.bus not in rows:
            raise CaseError(f"{g.where}: bus {g.bus} is not in the bus data")
        if g.in_service and g.bus not in isolated:
            gens.append(g)
    if isolated:
        out_warnings.append(f"{network.source}: {len(isolated)} isolated buses (type 4) dropped with their loads, "
                            f"shunts and generators: {_listed(sorted(isolated))}")

    by_gen: dict[tuple[int, str], MachineRecord] = {}
    all_gens = {(g.bus, g.id) for g in network.generators}
    for m in machines:
        if m.bus not in rows:
            raise CaseError(f"{m.where}: bus {m.bus} is not in {network.source}'s bus data")
        if (m.bus, m.id) not in all_gens:
            raise CaseError(f"{m.where}: no generator with ID {m.id!r} at bus {m.bus} in {network.source}")
        if (m.bus, m.id) in by_gen:
            raise CaseError(f"{m.where}: a second machine model for generator {m.id!r} at bus {m.bus} "
                            f"(the first: {by_gen[m.bus, m.id].where})")
        by_gen[m.bus, m.id] = m

    if not gens:
        raise CaseError(f"{network.source}: no machines (no in-service generator)")
    machine_rows, merged = [], {}  # bus -> [gen row sums, H, 1/x, mbase, units, VS set]
    order: list[int] = []
    for g in gens:
        kind = rows[g.bus][1]
        if kind == 1:
            raise CaseError(f"{g.where}: in-service generator {g.id!r} at bus {g.bus}, a PQ bus (type 1): a machine "
                            f"needs a PV or slack bus")
        m = by_gen.get((g.bus, g.id))
        if m is None:
            raise CaseError(f"{g.where}: generator {g.id!r} at bus {g.bus} has no machine model (GENCLS, GENROU, "
                            f"GENSAL) in {dynamics_name}")
        if g.mbase <= 0:
            raise CaseError(f"{g.where}: generator {g.id!r} at bus {g.bus} has MBASE {g.mbase:g}; it must be positive")
        if m.xd_prime is not None:
            xd, source = m.xd_prime, "X'd"
        elif g.zsorce_x is None:
            raise CaseError(f"{m.where}: GENCLS takes x'_d from the generator's ZSORCE (ZX), which "
                            f"{network.source} ({network.format}) does not hold")
        else:
            xd, source = g.zsorce_x, "ZSORCE ZX"
        if xd <= 0:
            raise CaseError(f"{g.where}: generator {g.id!r} at bus {g.bus}: x'_d from {source} is {xd:g}, not positive")
        h_sys, xd_sys = m.h_s * (g.mbase / base), xd * (base / g.mbase)  # exact when MBASE = SBASE
        if not (0 < h_sys < math.inf and 0 < xd_sys < math.inf):
            raise CaseError(f"{m.where}: H or x'_d out of range on the system base ({h_sys:g} s, {xd_sys:g} pu)")
        if g.bus not in merged:
            order.append(g.bus)
            merged[g.bus] = {"row": list(g.row), "h": 0.0, "y": 0.0, "mbase": 0.0, "ids": [], "vs": set()}
        else:
            acc = merged[g.bus]["row"]
            for c in (1, 2, 3, 4, 8, 9):  # Pg, Qg, Qmax, Qmin, Pmax, Pmin
                acc[c] += g.row[c]
        e = merged[g.bus]
        e["h"] += h_sys
        e["y"] += 1.0 / xd_sys
        e["mbase"] += g.mbase
        e["ids"].append(g.id)
        e["vs"].add(g.row[5])
        machine_rows.append([order.index(g.bus) + 1, g.bus, g.id, m.model, g.mbase, m.h_s, xd, source, m.damping,
                             h_sys, xd_sys, g.row[1], m.where])
    several = [f"{b} ({'+'.join(merged[b]['ids'])})" for b in order if len(merged[b]["ids"]) > 1]
    if several:
        out_warnings.append(f"generators merged into one equivalent machine at {len(several)} buses "
                            f"({_listed(several, 8)}): H summed on the system base, x'_d in parallel, P and Q summed")
    differ = [b for b in order if len(merged[b]["vs"]) > 1]
    if differ:
        out_warnings.append(f"merged generators with different VS at buses {_listed(differ)}: the first one's kept")

    for n, r in rows.items():
        if n in isolated:
            continue
        if r[1] == 3 and n not in merged:
            raise CaseError(f"{where[n]}: slack bus {n} has no in-service generator")
    pv_alone = [n for n, r in rows.items() if r[1] == 2 and n not in merged and n not in isolated]
    for n in pv_alone:
        rows[n][1] = 1
    if pv_alone:
        out_warnings.append(f"{network.source}: PV buses without an in-service generator become PQ: "
                            f"{_listed(pv_alone)}")

    kept = [n for n in rows if n not in isolated]
    for island in islands(kept, [(int(b.row[0]), int(b.row[1])) for b in branches]):
        where_first = where[island[0]]
        if not any(rows[n][1] == 3 for n in island):
            raise CaseError(f"{where_first}: the island of buses {_listed(island)} ({len(island)} buses) has no slack "
                            f"bus (type 3)")
        if not any(n in merged for n in island):
            raise CaseError(f"{where_first}: the island of buses {_listed(island)} ({len(island)} buses) has no "
                            f"machine")

    seen: dict[frozenset, int] = {}
    branch_rows, renamed = [], 0
    for br in branches:
        pair = frozenset((int(br.row[0]), int(br.row[1])))
        seen[pair] = seen.get(pair, 0) + 1
        branch_rows.append((*br.row, seen[pair]))
        renamed += bool(br.ckt) and br.ckt.lstrip("0") != str(seen[pair])
    if renamed:
        out_warnings.append(f"{network.source}: {renamed} branches' ckt (1, 2, ... among the branches of a bus pair, "
                            f"in record order) differ from their circuit identifiers CKT")
    gen_rows, dyn_rows = [], []
    for k, b in enumerate(order, 1):
        e = merged[b]
        row = e["row"]
        row[6], row[7] = e["mbase"], 1
        gen_rows.append(row)
        if not 0 < 1.0 / e["y"] < math.inf:
            raise CaseError(f"{network.source}: bus {b}'s merged x'_d underflows")
        dyn_rows.append((k, b, e["h"], 1.0 / e["y"], e["mbase"], len(e["ids"])))
    for label, table in (("bus", [rows[n] for n in kept]), ("branch", branch_rows), ("gen", gen_rows),
                         ("gen_dynamics", dyn_rows)):
        if not all(math.isfinite(v) for r in table for v in r):
            raise CaseError(f"{network.source}: a value of the converted {label} table overflows (not finite)")
    return CaseTables(
        base_mva=base,
        bus=Table.of(BUS_COLUMNS, [rows[n] for n in kept]),
        branch=Table.of((*BRANCH_COLUMNS, "ckt"), branch_rows),
        gen=Table.of(GEN_COLUMNS, gen_rows),
        gen_dynamics=Table.of(GEN_DYNAMICS_COLUMNS, dyn_rows),
        machines=Table.of(MACHINE_COLUMNS, machine_rows),
        warnings=tuple(out_warnings),
        rules=network.rules,
        title=network.title,
        frequency_hz=network.frequency_hz,
    )


def _read(path: Path) -> tuple[str, str]:
    """(text, sha256) of a source file; CaseError when it cannot be read."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CaseError(f"{path}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")  # PSS/E files are often Latin-1; any byte decodes
    return text, hashlib.sha256(data).hexdigest()


def import_case(paths) -> CaseTables:
    """The case tables of the source files ``paths``: one network file (``.raw`` or ``.m``)
    and one or more ``.dyr`` files with its machines (by extension)."""
    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    networks, dynamics = [], []
    for p in paths:
        kind = EXTENSIONS.get(p.suffix.lower())
        if kind is None:
            raise CaseError(f"{p}: unknown kind of file (.raw, .m or .dyr expected)")
        (networks if kind == "network" else dynamics).append(p)
    if len(networks) != 1:
        raise CaseError(f"one network file (.raw or .m) expected, got {len(networks)}"
                        + (f": {', '.join(p.name for p in networks)}" if networks else ""))
    net_path = networks[0]
    if not dynamics:
        raise CaseError(f"{net_path.name}: power-flow data hold no machine data (H, x'_d): give a .dyr with it")
    text, digest = _read(net_path)
    network = read_matpower(text, net_path.name) if net_path.suffix.lower() == ".m" else read_raw(text, net_path.name)
    sources = [SourceFile(net_path.name, digest, f"network: {network.format}")]
    machines, warnings = [], []
    for p in dynamics:
        text, digest = _read(p)
        found, warned = read_dyr(text, p.name)
        machines += found
        warnings += warned
        sources.append(SourceFile(p.name, digest, "dynamics: PSS/E DYR"))
    tables = build_tables(network, machines, " + ".join(p.name for p in dynamics), tuple(warnings))
    return CaseTables(**{**tables.__dict__, "sources": tuple(sources)})
