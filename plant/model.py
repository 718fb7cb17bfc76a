"""The grid model: the case, its operating point, and the reduced network per topology."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fedgrid.plant.dynamics import OMEGA_S, coupling
from fedgrid.plant.faults import GridEvent
from fedgrid.plant.network import DEFAULT_CASE, Case, load_case
from fedgrid.plant.powerflow import PowerFlowResult, solve_power_flow
from fedgrid.plant.reduction import MachineModel, Topology, init_machines, reduced_admittance


@dataclass
class GridModel:
    """Everything fixed about the grid; the coupling (C, S) per topology is cached."""

    case: Case
    power_flow: PowerFlowResult
    machines: MachineModel
    _cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_case(cls, case: Case) -> GridModel:
        """The operating point (power flow) and the machines of ``case``."""
        pf = solve_power_flow(case)
        return cls(case, pf, init_machines(case, pf))

    @classmethod
    def load(cls, source: str = DEFAULT_CASE) -> GridModel:
        """The model of a shipped case by name, or of the case in the folder ``source``."""
        return cls.from_case(load_case(source))

    @classmethod
    def ieee39(cls) -> GridModel:
        return cls.load(DEFAULT_CASE)

    @property
    def inertia_m(self) -> np.ndarray:
        """M_i = 2 H_i / omega_s in pu power s^2 / rad."""
        return 2.0 * self.case.inertia_s / OMEGA_S

    def coupling(self, topology: Topology) -> tuple[np.ndarray, np.ndarray]:
        """(C, S) = E_i E_k (G_ik, B_ik) of the Kron-reduced network for ``topology``."""
        if topology not in self._cache:
            y = reduced_admittance(self.case, self.machines, topology)
            self._cache[topology] = coupling(self.machines.e_internal, y)
        return self._cache[topology]

    def apply(self, topology: Topology, event: GridEvent) -> Topology:
        """The topology after ``event`` (bus and line names are MATPOWER numbers)."""
        idx = self.case.bus_index
        if event.kind == "fault":
            return topology.with_fault(idx[event.bus], event.impedance)
        if event.kind == "clear":
            return topology.without_fault(None if event.bus is None else idx[event.bus])
        if event.kind == "trip":  # of parallel circuits, the first still closed
            opened: list[int] = []
            for a, b in event.lines:
                closed = [k for k in self.case.circuits[frozenset((int(a), int(b)))]
                          if self.case.branch_on[k] and k not in topology.tripped and k not in opened]
                opened.append(closed[0] if closed else self.case.find_branch(a, b))
            return topology.with_trips(opened)
        raise ValueError(f"unknown event kind {event.kind!r}")
