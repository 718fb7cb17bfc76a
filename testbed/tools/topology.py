"""``testbed topology``: the weights and groups a case's topology gives, as markdown tables:
IIWFedAvg's weights (the paper's Table I) beside the coupling strategy's, their weight zones
by hops to the case's library faults (Table IV's bottom rows on IEEE 39) and the slow-coherency areas with the slow modes' frequencies. Pure: ``topology_tables``
computes, ``tables_text`` formats."""

from __future__ import annotations

import math

from fedgrid.plant import coherency
from fedgrid.plant.metrics import hop_distances, weight_zones
from fedgrid.plant.network import Case
from fedgrid.server.strategies import ClientUpdate, Context, make_strategy
from fedgrid.testbed.contracts.scenario.case_checks import default_reference

# the strategies compared: (column title, registry name, parameters)
COMPARED = (("IIWFedAvg", "iiwfedavg", {}), ("coupling", "coupling", {}),
            ("coupling a=1 b=1", "coupling", {"inertia_exponent": 1.0}), ("closeness", "closeness", {}))


def topology_tables(case: Case, reference: str, areas: tuple[int, ...]) -> dict:
    """Everything the command prints, for the clients of ``case`` (every generator but
    ``reference``): per-client H (s), s_i (pu/rad), Thevenin distance to the reference (pu),
    closeness c_i (1/pu) and each compared strategy's weights; the zones per fault of the case's library; per area count the areas and the slow modes' frequencies (Hz)."""
    clients = tuple(g for g in case.gen_names if g != reference)
    inertia = {g: float(h) for g, h in zip(case.gen_names, case.inertia_s)}
    net = coherency.pre_fault_network(case)
    k = coherency.synchronizing_matrix(net.e_internal, net.delta0, net.y_reduced)
    strength = dict(zip(case.gen_names, coherency.coupling_strength(k).tolist()))
    dist = coherency.thevenin_distance(net.y_reduced)[case.gen_by_name(reference)]
    closeness = dict(zip(case.gen_names, coherency.electrical_closeness(case).tolist()))
    updates = [ClientUpdate(g, 0, {}, 1, 0.0) for g in clients]
    ctx = Context(clients, inertia, case)
    weights = {title: make_strategy(name, ctx, params).weights(updates) for title, name, params in COMPARED}
    zones = {}
    for fault, spec in case.faults.items():
        hops = hop_distances(case, spec.bus)
        zones[fault] = {title: weight_zones({g: hops[g] for g in clients}, w) for title, w in weights.items()}
    lossless = coherency.lossless_part(k)
    grouping = {}
    for r in areas:
        lam, _ = coherency.slow_modes(net.inertia_m, lossless, r)
        grouping[r] = {"areas": coherency.slow_coherency_areas(case, r),
                       "modes_hz": [math.sqrt(max(x, 0.0)) / (2 * math.pi) for x in lam]}
    return {"clients": clients, "reference": reference, "inertia_s": inertia, "strength": strength,
            "distance_to_reference": dict(zip(case.gen_names, dist.tolist())), "closeness": closeness, "weights": weights, "zones": zones,
            "grouping": grouping}


def tables_text(t: dict) -> str:
    """The tables of ``topology_tables`` as markdown."""
    titles = list(t["weights"])
    ref = t["reference"]
    lines = [f"Weights over {', '.join(t['clients'])} (reference {ref}); s_i = sum_k abs(K_ik) at the pre-fault "
             f"operating point, D_i,{ref} = abs(Z_ii + Z_rr - 2 Z_ir) of the reduced network, c_i = 1 / mean_b D_ib "
             "over the buses", "",
             "| generator | H_i (s) | s_i (pu/rad) | D_i," + ref + " (pu) | c_i (1/pu) | "
             + " | ".join(f"w_i {x}" for x in titles) + " |",
             "| --- | --- | --- | --- | --- | " + " | ".join("---" for _ in titles) + " |"]
    for g in sorted(t["clients"], key=lambda g: -t["inertia_s"][g]):
        lines.append(f"| {g} | {t['inertia_s'][g]:.1f} | {t['strength'][g]:.3f} | {t['distance_to_reference'][g]:.4f} | "
                     f"{t['closeness'][g]:.3f} | " + " | ".join(f"{t['weights'][x][g]:.4f}" for x in titles) + " |")
    if t["zones"]:
        lines += ["", "Weight by zone (%) of hops to the fault bus: W_close <= 2, W_mod 3-4, W_far >= 5", "",
                  "| fault | " + " | ".join(f"{x} close / mod / far" for x in titles) + " |",
                  "| --- | " + " | ".join("---" for _ in titles) + " |"]
        for fault, by_title in t["zones"].items():
            cells = [" / ".join(f"{100 * by_title[x][z]:.1f}" for z in ("W_close", "W_mod", "W_far")) for x in titles]
            lines.append(f"| {fault} | " + " | ".join(cells) + " |")
    if t["grouping"]:
        lines += ["", "Slow-coherency areas (area 0 holds the first reference machine in the case's order)", "",
                  "| areas | members | slow modes (Hz) |", "| --- | --- | --- |"]
        for r, grp in t["grouping"].items():
            members = {}
            for g, a in grp["areas"].items():
                members.setdefault(a, []).append(g)
            text = "; ".join(f"{a}: {', '.join(gs)}" for a, gs in sorted(members.items()))
            lines.append(f"| {r} | {text} | " + ", ".join(f"{f:.2f}" for f in grp["modes_hz"]) + " |")
    return "\n".join(lines)


def parse_areas(text: str, n_gen: int) -> tuple[int, ...]:
    """``2,3,4`` -> (2, 3, 4); ValueError (one line) unless each is a whole number in 1..n_gen."""
    try:
        out = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"--areas: expected comma-separated counts in 1..{n_gen}, found {text!r}") from None
    if not all(1 <= r <= n_gen for r in out):
        raise ValueError(f"--areas: expected comma-separated counts in 1..{n_gen}, found {text!r}")
    return out


def reference_of(case: Case, reference: str | None) -> str:
    """The reference machine: the one named, by default ``grid.reference``'s default (the
    machine of largest H: IEEE 39's G1); a generator of the case."""
    reference = default_reference(case) if reference is None else reference
    if reference not in case.gen_names:
        raise ValueError(f"--reference: expected one of {', '.join(case.gen_names)}, found {reference!r}")
    return reference
