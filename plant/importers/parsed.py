"""What the readers give: a network's power-flow data in MATPOWER's layout (from a ``.m`` or
a ``.raw``) and its machines' dynamic data (from a ``.dyr``), before they are checked,
matched and written as a case folder (``tables``).

Units are MATPOWER's throughout: powers in MW / Mvar (shunts Gs, Bs as MW consumed / Mvar
injected at V = 1 pu), impedances in pu on the system base ``base_mva``, voltages in pu,
angles in degrees. Machine constants stay on their machine base (``mbase`` MVA) here.
"""

from __future__ import annotations

from dataclasses import dataclass

# MATPOWER's columns (plant/data/ieee39/README.md), in its order
BUS_COLUMNS = ("bus_i", "type", "Pd", "Qd", "Gs", "Bs", "area", "Vm", "Va", "baseKV", "zone", "Vmax", "Vmin")
GEN_COLUMNS = ("bus", "Pg", "Qg", "Qmax", "Qmin", "Vg", "mBase", "status", "Pmax", "Pmin", "Pc1", "Pc2", "Qc1min",
               "Qc1max", "Qc2min", "Qc2max", "ramp_agc", "ramp_10", "ramp_30", "ramp_q", "apf")
BRANCH_COLUMNS = ("fbus", "tbus", "r", "x", "b", "rateA", "rateB", "rateC", "ratio", "angle", "status", "angmin",
                  "angmax")
INT_COLUMNS = {"bus_i", "type", "area", "zone", "bus", "status", "fbus", "tbus", "gen", "ckt", "units"}


@dataclass(frozen=True)
class SourceBus:
    row: tuple[float, ...]  # BUS_COLUMNS
    where: str

    @property
    def number(self) -> int:
        return int(self.row[0])

    @property
    def kind(self) -> int:
        return int(self.row[1])


@dataclass(frozen=True)
class SourceGenerator:
    """One generator record of the power-flow data."""

    bus: int
    id: str  # PSS/E's machine ID ('1' -> "1"); in a .m "1", "2", ... per bus in row order
    row: tuple[float, ...]  # GEN_COLUMNS
    in_service: bool
    mbase: float  # MVA, the base of the machine's dynamic data
    zsorce_x: float | None  # ZX (x of ZSORCE) in pu on mbase; None where the format has none (.m)
    where: str


@dataclass(frozen=True)
class SourceBranch:
    """A line, a two-winding transformer or one winding of a three-winding one."""

    row: tuple[float, ...]  # BRANCH_COLUMNS
    ckt: str  # the source's circuit identifier ("" where the format has none)
    where: str


@dataclass(frozen=True)
class PowerFlowData:
    """A network's power-flow data read from one file."""

    source: str  # the file's name
    format: str  # "PSS/E RAW version 33", "MATPOWER case"
    base_mva: float
    frequency_hz: float | None
    title: str
    buses: tuple[SourceBus, ...]
    generators: tuple[SourceGenerator, ...]
    branches: tuple[SourceBranch, ...]
    warnings: tuple[str, ...] = ()
    rules: tuple[str, ...] = ()  # conversion rules that applied (for the case folder's README)


@dataclass(frozen=True)
class MachineRecord:
    """A synchronous-machine record of a ``.dyr``, reduced to the classical model's data."""

    bus: int
    id: str  # the machine ID, matched to a generator's ID at the same bus
    model: str  # GENCLS, GENROU, GENSAL, GENROE, GENSAE
    h_s: float  # inertia constant H in s on the machine base
    damping: float  # D in pu on the machine base (not used by the classical model here)
    xd_prime: float | None  # x'_d in pu on the machine base; None for GENCLS (ZSORCE's ZX)
    where: str
