"""Grid events and fault libraries. Each case folder may hold its library (``faults.csv``,
``parse_fault_table``); IEEE 39's holds the paper's F1..F5 (its Table II) and the training
contingencies T1..T4 (not the paper's: other buses and lines of IEEE 39, for training on
several faults and testing on F2..F5 that the model has not seen).

Buses and lines are named by MATPOWER bus numbers; times in seconds of simulated time.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass

T_FAULT_S = 0.5  # fault inception, s
T_CLEAR_S = 0.75  # clearing by line trip, s


@dataclass(frozen=True)
class GridEvent:
    """One switching action at time ``t`` (s).

    kind ``fault``: three-phase fault at ``bus``; ``impedance`` r + jx in pu, None = bolted.
    kind ``clear``: the fault at ``bus`` is extinguished (``bus`` None: every fault).
    kind ``trip``: the branches ``lines`` (pairs of bus numbers) are opened.
    """

    t: float
    kind: str
    bus: int | None = None
    lines: tuple[tuple[int, int], ...] = ()
    impedance: complex | None = None

    def describe(self) -> str:
        if self.kind == "fault":
            z = "bolted" if self.impedance is None else f"Zf={self.impedance.real:g}+j{self.impedance.imag:g} pu"
            return f"three-phase fault at bus {self.bus} ({z})"
        if self.kind == "clear":
            return "fault cleared" if self.bus is None else f"fault at bus {self.bus} cleared"
        return "trip " + ", ".join(f"{a}-{b}" for a, b in self.lines)


@dataclass(frozen=True)
class FaultSpec:
    """A contingency: fault at ``bus``, cleared by tripping ``trip``."""

    bus: int
    trip: tuple[tuple[int, int], ...]


FAULTS_FILE = "faults.csv"  # a case folder's fault library: name,bus,trip[,note]


def parse_fault_table(text: str) -> dict[str, FaultSpec]:
    """A case's fault library from its ``faults.csv``: one row per contingency, ``name``
    (F1, ...), ``bus`` (the faulted bus, a MATPOWER number) and ``trip`` (the branches opened
    at clearing, ``a-b`` pairs of bus numbers separated by ``;``; where parallel circuits join
    a pair, one trip opens one circuit), and any other columns (``note``) ignored. ValueError
    (one line) on a malformed table."""
    rows = [r for r in csv.reader(text.splitlines()) if r]
    if not rows or not {"name", "bus", "trip"} <= {h.strip() for h in rows[0]}:
        raise ValueError(f"{FAULTS_FILE}: a header with name,bus,trip expected")
    header = [h.strip() for h in rows[0]]
    out: dict[str, FaultSpec] = {}
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{FAULTS_FILE} line {n}: {len(header)} values expected, found {len(row)}")
        f = {h: v.strip() for h, v in zip(header, row)}
        try:
            trip = tuple(tuple(int(b) for b in pair.split("-")) for pair in f["trip"].split(";"))
            spec = FaultSpec(int(f["bus"]), trip)
        except ValueError:
            raise ValueError(f"{FAULTS_FILE} line {n}: bus a whole number and trip a-b[;c-d...], "
                             f"found {f['bus']!r}, {f['trip']!r}") from None
        if any(len(pair) != 2 for pair in trip) or not f["name"] or f["name"] in out:
            raise ValueError(f"{FAULTS_FILE} line {n}: a new name and pairs of buses expected")
        out[f["name"]] = spec
    return out


PAPER_FAULTS = ("F1", "F2", "F3", "F4", "F5")  # the paper's Table II; the rest of the library is the testbed's


def contingency_events(spec: FaultSpec, t_fault: float, t_clear: float, impedance: complex | None) -> list[GridEvent]:
    """Fault at ``t_fault``, cleared at ``t_clear`` by tripping the listed lines."""
    return [
        GridEvent(t_fault, "fault", bus=spec.bus, impedance=impedance),
        GridEvent(t_clear, "clear", bus=spec.bus),
        GridEvent(t_clear, "trip", lines=spec.trip),
    ]
