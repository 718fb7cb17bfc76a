"""A fault library for a case that has none: the most heavily loaded lines.

Rule (reproducible from the case alone): at the solved operating point, take every
in-service line (not a transformer: ``ratio`` 0 in MATPOWER's sense, tap 1 and no shift)
whose trip leaves the network connected, order them by the active power they carry
(``max(|P_from|, |P_to|)``, pu), and keep the first ``n`` whose faulted bus is at least
``SPREAD_HOPS`` branches from every faulted bus kept before (faults in different places). Each
contingency is a three-phase fault at the line's from bus (the end the branch table lists
first), cleared by tripping that line (one circuit where several join the pair). Named
F1..Fn in that order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fedgrid.plant.faults import FAULTS_FILE, FaultSpec
from fedgrid.plant.network import Case, load_case
from fedgrid.plant.powerflow import solve_power_flow

SPREAD_HOPS = 3  # least distance (branches) between two faulted buses of the library


def branch_flows_pu(case: Case) -> np.ndarray:
    """max(|P_from|, |P_to|) per branch (pu on the system base) at the solved operating
    point (MATPOWER's pi model, as ``bus_admittance``); 0 for a branch out of service."""
    v = solve_power_flow(case).voltage
    ys = 1.0 / (case.r + 1j * case.x)
    t = case.tap * np.exp(1j * case.shift_rad)
    ytt = ys + 0.5j * case.b
    vf, vt = v[case.f_bus], v[case.t_bus]
    i_f = ytt / (t * np.conj(t)) * vf - ys / np.conj(t) * vt
    i_t = -ys / t * vf + ytt * vt
    flow = np.maximum(np.abs((vf * np.conj(i_f)).real), np.abs((vt * np.conj(i_t)).real))
    return np.where(case.branch_on, flow, 0.0)


def heaviest_line_faults(case: Case, n: int = 5) -> dict[str, FaultSpec]:
    """F1..Fn by the rule of this module's docstring (fewer if the case has fewer such lines)."""
    import networkx as nx  # heavy: only ``testbed case import`` needs it, not every process that parses a scenario

    flows = branch_flows_pu(case)
    graph = nx.MultiGraph()
    graph.add_nodes_from(int(b) for b in case.bus_ids)
    edges = {}
    for k in np.flatnonzero(case.branch_on):
        a, b = int(case.bus_ids[case.f_bus[k]]), int(case.bus_ids[case.t_bus[k]])
        edges[k] = (a, b, graph.add_edge(a, b))
    line = (case.tap == 1.0) & (case.shift_rad == 0.0)
    out: dict[str, FaultSpec] = {}
    near: set[int] = set()  # buses within SPREAD_HOPS - 1 of a faulted bus
    for k in sorted(edges, key=lambda k: (-flows[k], k)):
        a, b, key = edges[k]
        if not line[k] or a in near:
            continue
        graph.remove_edge(a, b, key)
        connected = nx.is_connected(graph)
        graph.add_edge(a, b, key)
        if connected:
            out[f"F{len(out) + 1}"] = FaultSpec(a, ((a, b),))
            near |= set(nx.single_source_shortest_path_length(graph, a, cutoff=SPREAD_HOPS - 1))
        if len(out) == n:
            break
    return out


def fault_table(faults: dict[str, FaultSpec], flows: dict[str, float] | None = None) -> str:
    """``faults.csv`` text for ``faults`` (``flows``: the MW each tripped line carried, noted)."""
    rows = ["name,bus,trip,note"]
    for name, spec in faults.items():
        note = "heaviest-loaded line rule (plant/importers/fault_library.py)"
        if flows and name in flows:
            note += f"; the line carried {flows[name]:.0f} MW"
        rows.append(f"{name},{spec.bus},{';'.join(f'{a}-{b}' for a, b in spec.trip)},{note}")
    return "\n".join(rows) + "\n"


def write_fault_library(folder, n: int = 5) -> dict[str, FaultSpec]:
    """Write ``folder``'s ``faults.csv`` by the rule above (``n`` contingencies, each noted
    with the MW its line carried) and return the library."""
    case = load_case(folder)
    found = heaviest_line_faults(case, n)
    flows = branch_flows_pu(case)
    mw = {k: flows[case.find_branch(*spec.trip[0])] * case.base_mva for k, spec in found.items()}
    Path(folder, FAULTS_FILE).write_text(fault_table(found, mw))
    return found
