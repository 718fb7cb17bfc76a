"""Network cases as plain tables, and their bus admittance matrix.

A case is a folder of CSV tables in MATPOWER's layout plus classical machine data, and
optionally its fault library (``faults.csv``). Shipped: IEEE 39 (``plant/data/ieee39/``; its
README describes every file and column), Kundur's two areas, IEEE 14, NPCC and WECC
(converted from PSS/E files by ``plant/importers``; their READMEs name sources and rules).
Units follow MATPOWER: powers in MW / Mvar in the tables, converted to per unit on
``base_mva`` here; impedances in pu; angles in degrees in the tables and radians in code.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from fedgrid.plant.faults import FAULTS_FILE, FaultSpec, parse_fault_table
from fedgrid.plant.portable_linalg import complex_array
from fedgrid.plant.portable_math import sincos_array

DEFAULT_CASE = "ieee39"
SHIPPED_CASES = {  # case name -> package holding its tables
    "ieee39": "fedgrid.plant.data.ieee39",
    "kundur": "fedgrid.plant.data.kundur",
    "npcc": "fedgrid.plant.data.npcc",
    "wecc": "fedgrid.plant.data.wecc",
    "ieee14": "fedgrid.plant.data.ieee14",
}
DATA_PACKAGE = SHIPPED_CASES[DEFAULT_CASE]
CASE_FILES = ("baseMVA.txt", "bus.csv", "branch.csv", "gen.csv", "gen_dynamics.csv")
COLUMNS = {  # the columns a case's tables must have (MATPOWER's others may be there too)
    "bus.csv": ("bus_i", "type", "Pd", "Qd", "Gs", "Bs", "Vm", "Va"),
    "branch.csv": ("fbus", "tbus", "r", "x", "b", "ratio", "angle", "status"),
    "gen.csv": ("bus", "Pg", "Vg"),
    "gen_dynamics.csv": ("gen", "bus", "H_s", "xd_prime_pu"),
}


class CaseError(ValueError):
    """A case folder that cannot be read as a case; the message is one line."""


def case_folder(source: str | Path):
    """The folder of a case: a shipped case by name (``ieee39``), otherwise a path."""
    if isinstance(source, str) and source in SHIPPED_CASES:
        return resources.files(SHIPPED_CASES[source])
    return Path(source)


def case_files(source: str | Path) -> list:
    """The tables that determine a case's network and machines (``CASE_FILES``), by name:
    what the model cache hashes. The fault library (``faults.csv``) is not among them: a
    scenario holds its faults resolved to bus and trip."""
    folder = case_folder(source)
    return [folder.joinpath(n) for n in CASE_FILES]


def _read_csv(folder, name: str) -> dict[str, np.ndarray]:
    try:
        text = folder.joinpath(name).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"no readable {name} ({type(exc).__name__})") from None
    rows = [r for r in csv.reader(text.splitlines()) if r]
    if len(rows) < 2:
        raise CaseError(f"{name}: a header and at least one row expected")
    header, body = [h.strip() for h in rows[0]], rows[1:]
    missing = [c for c in COLUMNS.get(name, ()) if c not in header]
    if missing:
        raise CaseError(f"{name}: no column {', '.join(missing)}")
    if any(len(r) != len(header) for r in body):
        raise CaseError(f"{name}: every row needs {len(header)} values")
    try:
        cols = list(zip(*body))
        out = {h: np.array([float(v) for v in c]) for h, c in zip(header, cols)}
    except ValueError as exc:
        raise CaseError(f"{name}: {exc}") from None
    if not all(np.all(np.isfinite(v)) for v in out.values()):
        raise CaseError(f"{name}: non-finite values")
    return out


@dataclass(frozen=True)
class Case:
    """A MATPOWER-style network case with classical generator data.

    Bus arrays are indexed by position (0..n_bus-1); ``bus_ids`` maps positions to MATPOWER
    bus numbers. Generator arrays are in the order of ``gen_dynamics.csv`` (``gen_names``: G1..G10 on
    IEEE 39, the paper's numbering). Several branches may join one pair of buses (parallel
    circuits, numbered by branch.csv's optional ``ckt`` column, else 1, 2, ... in file order);
    ``find_branch`` names one of them (see there).
    """

    base_mva: float
    bus_ids: np.ndarray  # int [n_bus], MATPOWER bus numbers
    bus_type: np.ndarray  # int [n_bus], 1 PQ, 2 PV, 3 slack
    p_load: np.ndarray  # pu [n_bus]
    q_load: np.ndarray  # pu [n_bus]
    g_shunt: np.ndarray  # pu [n_bus], at V = 1 pu
    b_shunt: np.ndarray  # pu [n_bus]
    vm_stored: np.ndarray  # pu [n_bus], MATPOWER's stored solution
    va_stored_deg: np.ndarray  # deg [n_bus]
    f_bus: np.ndarray  # int [n_branch], bus positions
    t_bus: np.ndarray  # int [n_branch]
    r: np.ndarray  # pu [n_branch]
    x: np.ndarray  # pu [n_branch]
    b: np.ndarray  # pu total line charging [n_branch]
    tap: np.ndarray  # off-nominal ratio, 1 for lines [n_branch]
    shift_rad: np.ndarray  # phase shift [n_branch]
    branch_on: np.ndarray  # bool [n_branch]
    gen_names: tuple[str, ...]  # "G<gen>" per row of gen_dynamics.csv ("G1", ..., "G10" on IEEE 39)
    gen_bus: np.ndarray  # int [n_gen], bus positions
    p_gen: np.ndarray  # pu [n_gen], scheduled (slack: initial guess)
    v_set: np.ndarray  # pu [n_gen]
    inertia_s: np.ndarray  # H in s on the system base [n_gen]
    xd_prime: np.ndarray  # x'_d in pu on the system base [n_gen]
    ckt: np.ndarray | None = None  # int [n_branch], circuit number among the branches of one bus pair (None: 1, 2, ...)
    faults: dict[str, FaultSpec] = field(default_factory=dict)  # the fault library (faults.csv), by name

    @property
    def n_bus(self) -> int:
        return len(self.bus_ids)

    @property
    def n_gen(self) -> int:
        return len(self.gen_names)

    @cached_property
    def bus_index(self) -> dict[int, int]:
        """MATPOWER bus number -> position."""
        return {int(b): i for i, b in enumerate(self.bus_ids)}

    @cached_property
    def circuits(self) -> dict[frozenset[int], tuple[int, ...]]:
        """Unordered pair of MATPOWER bus numbers -> positions of the branches joining them
        (parallel circuits: Kundur's two-area case has double and triple lines), by circuit
        number ``ckt``; one position per pair on IEEE 39."""
        found: dict[frozenset[int], list[int]] = {}
        for k, (f, t) in enumerate(zip(self.f_bus, self.t_bus)):
            found.setdefault(frozenset((int(self.bus_ids[f]), int(self.bus_ids[t]))), []).append(k)
        numbers = self.circuit_numbers
        return {pair: tuple(sorted(ks, key=lambda k: numbers[k])) for pair, ks in found.items()}

    @cached_property
    def circuit_numbers(self) -> np.ndarray:
        """int [n_branch]: branch.csv's ``ckt`` column, or 1, 2, ... per bus pair in file order."""
        if self.ckt is not None:
            return np.asarray(self.ckt, dtype=int)
        seen: dict[frozenset[int], int] = {}
        out = np.ones(len(self.f_bus), dtype=int)
        for k, (f, t) in enumerate(zip(self.f_bus, self.t_bus)):
            pair = frozenset((int(f), int(t)))
            seen[pair] = out[k] = seen.get(pair, 0) + 1
        return out

    @cached_property
    def branch_index(self) -> dict[frozenset[int], int]:
        """Unordered pair of MATPOWER bus numbers -> the position ``find_branch`` gives: its
        first in-service circuit (its first circuit when none is in service)."""
        return {pair: next((k for k in ks if self.branch_on[k]), ks[0]) for pair, ks in self.circuits.items()}

    def find_branch(self, a: int, b: int, ckt: int | None = None) -> int:
        """Position of the branch between MATPOWER buses ``a`` and ``b``; KeyError if none.

        Where parallel circuits join ``a`` and ``b``, the first of them in service (lowest
        ``ckt``), so a trip of the pair opens one circuit and leaves the others closed;
        ``ckt`` picks a circuit by its number instead. With one branch per pair (IEEE 39)
        this is that branch, as before."""
        pair = frozenset((int(a), int(b)))
        if ckt is None:
            return self.branch_index[pair]
        for k in self.circuits[pair]:
            if self.circuit_numbers[k] == int(ckt):
                return k
        raise KeyError(f"no circuit {ckt} between buses {a} and {b}")

    def gen_by_name(self, name: str) -> int:
        return self.gen_names.index(name)


def load_ieee39() -> Case:
    """The case39 network shipped under ``plant/data/ieee39/``."""
    return load_case(DEFAULT_CASE)


def load_case(source: str | Path = DEFAULT_CASE) -> Case:
    """The case named ``source`` (a shipped one, ``ieee39``) or in the folder ``source``;
    CaseError (one line) when it cannot be read or is not consistent."""
    folder = case_folder(source)
    try:
        if not folder.is_dir():
            raise CaseError("not a folder")
    except (OSError, ValueError) as exc:
        raise CaseError(f"not a folder ({exc})") from None
    try:
        base = float(folder.joinpath("baseMVA.txt").read_text().split()[0])
    except (OSError, UnicodeDecodeError, IndexError, ValueError):
        raise CaseError("no readable baseMVA.txt (the system base in MVA)") from None
    if not math.isfinite(base) or base <= 0:
        raise CaseError("baseMVA.txt: a positive base in MVA expected")
    bus = _read_csv(folder, "bus.csv")
    branch = _read_csv(folder, "branch.csv")
    gen = _read_csv(folder, "gen.csv")
    dyn = _read_csv(folder, "gen_dynamics.csv")
    bus_ids = bus["bus_i"].astype(int)
    index = {int(b): i for i, b in enumerate(bus_ids)}
    if len(index) != len(bus_ids):
        raise CaseError("bus.csv: bus numbers must differ")
    for name, table, cols in (("branch.csv", branch, ("fbus", "tbus")), ("gen.csv", gen, ("bus",)),
                              ("gen_dynamics.csv", dyn, ("bus",))):
        unknown = sorted({int(b) for c in cols for b in table[c]} - set(index))
        if unknown:
            raise CaseError(f"{name}: buses {unknown} are not in bus.csv")
    gen_buses = list(gen["bus"].astype(int))
    if sorted(gen_buses) != sorted(int(b) for b in dyn["bus"]) or len(set(gen_buses)) != len(gen_buses):
        raise CaseError("gen_dynamics.csv: one row per generator of gen.csv (by bus), one generator per bus")
    names = tuple(f"G{int(g)}" for g in dyn["gen"])
    if len(set(names)) != len(names) or any(g != int(g) for g in dyn["gen"]):
        raise CaseError("gen_dynamics.csv: the gen column must hold distinct whole numbers")
    if not np.any(bus["type"] == 3):
        raise CaseError("bus.csv: no reference bus (type 3)")
    if np.any(dyn["H_s"] <= 0) or np.any(dyn["xd_prime_pu"] <= 0):
        raise CaseError("gen_dynamics.csv: H_s and xd_prime_pu must be positive")
    if "ckt" in branch:  # optional: the circuit number of parallel branches (1, 2, ... per bus pair)
        pairs = [(frozenset((int(f), int(t))), c) for f, t, c in zip(branch["fbus"], branch["tbus"], branch["ckt"])]
        if any(c != int(c) or c < 1 for _, c in pairs) or len(set(pairs)) != len(pairs):
            raise CaseError("branch.csv: ckt must be a whole number >= 1, different for the branches of one bus pair")
    order = [gen_buses.index(int(b)) for b in dyn["bus"]]
    ratio = branch["ratio"]
    faults = _read_faults(folder)
    pairs = {frozenset((int(f), int(t))) for f, t in zip(branch["fbus"], branch["tbus"])}
    for name, spec in faults.items():
        if spec.bus not in index or any(frozenset(line) not in pairs for line in spec.trip):
            raise CaseError(f"{FAULTS_FILE}: fault {name}'s bus or lines are not in the case")
    return Case(
        base_mva=base,
        bus_ids=bus_ids,
        bus_type=bus["type"].astype(int),
        p_load=bus["Pd"] / base,
        q_load=bus["Qd"] / base,
        g_shunt=bus["Gs"] / base,
        b_shunt=bus["Bs"] / base,
        vm_stored=bus["Vm"],
        va_stored_deg=bus["Va"],
        f_bus=np.array([index[int(b)] for b in branch["fbus"]]),
        t_bus=np.array([index[int(b)] for b in branch["tbus"]]),
        r=branch["r"],
        x=branch["x"],
        b=branch["b"],
        tap=np.where(ratio == 0.0, 1.0, ratio),
        shift_rad=np.deg2rad(branch["angle"]),
        branch_on=branch["status"] > 0,
        gen_names=names,
        gen_bus=np.array([index[int(b)] for b in dyn["bus"]]),
        p_gen=gen["Pg"][order] / base,
        v_set=gen["Vg"][order],
        inertia_s=dyn["H_s"],
        xd_prime=dyn["xd_prime_pu"],
        ckt=branch["ckt"].astype(int) if "ckt" in branch else None,
        faults=faults,
    )


def _read_faults(folder) -> dict[str, FaultSpec]:
    """The case's fault library (``faults.csv``), empty without one."""
    path = folder.joinpath(FAULTS_FILE)
    if not path.is_file():
        return {}
    try:
        return parse_fault_table(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CaseError(str(exc).split("\n")[0]) from None


def bus_admittance(case: Case, branch_on: np.ndarray | None = None) -> np.ndarray:
    """Dense complex bus admittance matrix [n_bus, n_bus] in pu (MATPOWER's pi model).

    ``branch_on`` (bool [n_branch]) selects the branches in service; default: the case's.
    """
    on = case.branch_on if branch_on is None else branch_on
    # complex arithmetic as (re, im) pairs of single IEEE operations and the portable
    # sin/cos (numpy's complex products use an FMA on some CPUs): the same bits everywhere
    den = case.r * case.r + case.x * case.x
    ys_r, ys_i = case.r / den, -case.x / den  # 1 / (r + jx)
    s, c = sincos_array(np.ascontiguousarray(case.shift_rad, dtype=float))
    t_r, t_i = case.tap * c, case.tap * s  # tap e^(j shift)
    t2 = t_r * t_r + t_i * t_i
    yff = complex_array(ys_r / t2, (ys_i + 0.5 * case.b) / t2)  # (ys + j b/2) / |t|^2
    ytt = complex_array(ys_r, ys_i + 0.5 * case.b)
    yft = complex_array(-(ys_r * t_r - ys_i * t_i) / t2, -(ys_r * t_i + ys_i * t_r) / t2)  # -ys / conj(t)
    ytf = complex_array(-(ys_r * t_r + ys_i * t_i) / t2, -(ys_i * t_r - ys_r * t_i) / t2)  # -ys / t
    y = np.zeros((case.n_bus, case.n_bus), dtype=complex)
    f, tb = case.f_bus[on], case.t_bus[on]
    np.add.at(y, (f, f), yff[on])
    np.add.at(y, (tb, tb), ytt[on])
    np.add.at(y, (f, tb), yft[on])
    np.add.at(y, (tb, f), ytf[on])
    y[np.diag_indices(case.n_bus)] += complex_array(case.g_shunt, case.b_shunt)
    return y


def islands(buses: list[int], edges: list[tuple[int, int]]) -> list[list[int]]:
    """The connected parts of the network of ``buses`` joined by ``edges`` (bus pairs, each
    bus one of ``buses``), each in the order of ``buses`` (a union-find; no networkx, whose
    import costs a process's start-up 0.2 s or more, and every process parses a scenario)."""
    parent = {b: b for b in buses}

    def root(b):
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        return b

    for f, t in edges:
        parent[root(f)] = root(t)
    groups: dict[int, list[int]] = {}
    for b in buses:
        groups.setdefault(root(b), []).append(b)
    return list(groups.values())
