"""The IEEE 39-bus network as plain tables, and its bus admittance matrix.

Units follow MATPOWER (see ``plant/data/ieee39/README.md``): powers in MW / Mvar in the
tables, converted to per unit on ``base_mva`` here; impedances in pu; angles in degrees in the
tables and radians in code.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import cached_property
from importlib import resources

import numpy as np

DATA_PACKAGE = "fedgrid.plant.data.ieee39"


def _read_csv(name: str) -> dict[str, np.ndarray]:
    text = resources.files(DATA_PACKAGE).joinpath(name).read_text()
    rows = list(csv.reader(text.splitlines()))
    header, body = rows[0], rows[1:]
    cols = list(zip(*body))
    return {h: np.array([float(v) for v in c]) for h, c in zip(header, cols)}


@dataclass(frozen=True)
class Case:
    """A MATPOWER-style network case with classical generator data.

    Bus arrays are indexed by position (0..n_bus-1); ``bus_ids`` maps positions to MATPOWER
    bus numbers. Generator arrays are in paper order G1..G10 (``gen_names``).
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
    gen_names: tuple[str, ...]  # ("G1", ..., "G10")
    gen_bus: np.ndarray  # int [n_gen], bus positions
    p_gen: np.ndarray  # pu [n_gen], scheduled (slack: initial guess)
    v_set: np.ndarray  # pu [n_gen]
    inertia_s: np.ndarray  # H in s on the system base [n_gen]
    xd_prime: np.ndarray  # x'_d in pu on the system base [n_gen]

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
    def branch_index(self) -> dict[frozenset[int], int]:
        """Unordered pair of MATPOWER bus numbers -> branch position."""
        return {
            frozenset((int(self.bus_ids[f]), int(self.bus_ids[t]))): k
            for k, (f, t) in enumerate(zip(self.f_bus, self.t_bus))
        }

    def find_branch(self, a: int, b: int) -> int:
        """Position of the branch between MATPOWER buses ``a`` and ``b``; KeyError if none."""
        return self.branch_index[frozenset((int(a), int(b)))]

    def gen_by_name(self, name: str) -> int:
        return self.gen_names.index(name)


def load_ieee39() -> Case:
    """The case39 network shipped under ``plant/data/ieee39/``."""
    base = float(resources.files(DATA_PACKAGE).joinpath("baseMVA.txt").read_text().split()[0])
    bus = _read_csv("bus.csv")
    branch = _read_csv("branch.csv")
    gen = _read_csv("gen.csv")
    dyn = _read_csv("gen_dynamics.csv")
    bus_ids = bus["bus_i"].astype(int)
    index = {int(b): i for i, b in enumerate(bus_ids)}
    order = [list(gen["bus"].astype(int)).index(int(b)) for b in dyn["bus"]]
    ratio = branch["ratio"]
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
        gen_names=tuple(f"G{int(g)}" for g in dyn["gen"]),
        gen_bus=np.array([index[int(b)] for b in dyn["bus"]]),
        p_gen=gen["Pg"][order] / base,
        v_set=gen["Vg"][order],
        inertia_s=dyn["H_s"],
        xd_prime=dyn["xd_prime_pu"],
    )


def bus_admittance(case: Case, branch_on: np.ndarray | None = None) -> np.ndarray:
    """Dense complex bus admittance matrix [n_bus, n_bus] in pu (MATPOWER's pi model).

    ``branch_on`` (bool [n_branch]) selects the branches in service; default: the case's.
    """
    on = case.branch_on if branch_on is None else branch_on
    ys = 1.0 / (case.r + 1j * case.x)
    t = case.tap * np.exp(1j * case.shift_rad)
    ytt = ys + 0.5j * case.b
    yff = ytt / (t * np.conj(t))
    yft = -ys / np.conj(t)
    ytf = -ys / t
    y = np.zeros((case.n_bus, case.n_bus), dtype=complex)
    f, tb = case.f_bus[on], case.t_bus[on]
    np.add.at(y, (f, f), yff[on])
    np.add.at(y, (tb, tb), ytt[on])
    np.add.at(y, (f, tb), yft[on])
    np.add.at(y, (tb, f), ytf[on])
    y[np.diag_indices(case.n_bus)] += case.g_shunt + 1j * case.b_shunt
    return y
