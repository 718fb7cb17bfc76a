"""The metrics of one run (what ``metrics.json`` holds), from its trajectory and scenario."""

from __future__ import annotations

import math
from itertools import groupby
from pathlib import Path

import numpy as np

from fedgrid.plant import metrics
from fedgrid.plant.network import Case
from fedgrid.plant.trajectory import step_index
from fedgrid.testbed.contracts.names import gen_of
from fedgrid.testbed.contracts.rundir import (
    EVENTS_FILE,
    read_rounds_if_any,
    read_trajectory,
    write_events,
    write_metrics,
    write_provenance,
)
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.runs.accounting import communication, control_steps
from fedgrid.testbed.runs.attack_metrics import adversary_metrics
from fedgrid.testbed.runs.provenance import provenance


def run_metrics(t: np.ndarray, delta: np.ndarray, omega: np.ndarray, p_u: np.ndarray,
                scenario: Scenario, case: Case, p_ess: np.ndarray | None = None, soc: np.ndarray | None = None) -> dict:
    """Per-generator nadir (rad/s), stability time (s), DF (%), hops to the fault, and the
    system figures, over the window ``t in [0, min(metrics_window, horizon)]``. The system
    figures average over the generators with an agent (``scenario.agents``: G2..G10 on IEEE
    39); pole slips count against the reference machine.

    Beside them (``ess_metrics``): the ESS figures from the power the ESS delivered, ``p_ess``
    with ratings, else the set-points ``p_u`` (then the same thing), and the time to
    synchronism."""
    ps, gens, controlled_gens = scenario.plant, scenario.generators, scenario.agents
    if tuple(case.gen_names) != gens:
        raise ValueError(f"the case's generators {case.gen_names} are not the scenario's {gens}")
    n = step_index(min(ps.metrics_window, ps.horizon), ps.dt) + 1
    t, delta, omega, p_u = t[:n], delta[:n], omega[:n], p_u[:n]
    # the state finite and in bounds over the whole window: else the run diverged (plant.limits
    # ended it early, or an old record holds NaN) and it is neither stabilized nor synchronous
    complete = bool(len(t) == n and np.isfinite(delta).all() and np.isfinite(omega).all())
    t_act = scenario.activation_time
    k_act = scenario.activation_step
    nadir = metrics.nadir(omega)
    st = metrics.stability_time(t, omega, t_act, ps.stability_band)
    df = metrics.destabilizing_fraction(p_u, metrics.rocof(omega, ps.dt), ps.dt, ps.df_tau, k_act)
    hops = metrics.hop_distances(case, scenario.fault.bus) if scenario.fault else {g: None for g in gens}
    spread = metrics.angle_spread_from_coi(delta, case.inertia_s)
    slips = metrics.pole_slips(delta, scenario.reference_index)
    controlled = np.array([gens.index(g) for g in controlled_gens])
    avg = metrics.system_stability_time(st[controlled])
    zones = None
    if scenario.fault is not None:  # the IIWFedAvg weight budget of the agents by distance to the fault (Table IV)
        w = metrics.inertia_weights({g: float(h) for g, h in zip(case.gen_names, case.inertia_s)
                                     if g in controlled_gens})
        zones = {z: 100.0 * v for z, v in metrics.weight_zones({g: hops[g] for g in w}, w).items()}
    out = {
        "generators": {
            g: {"nadir": float(nadir[i]), "stability_time_s": float(st[i]), "df_percent": float(df[i]), "hops": hops[g],
                "pole_slips": int(slips[i])}
            for i, g in enumerate(gens)
        },
        "average_stability_time_s": avg,
        "stabilized": bool(complete and math.isfinite(avg)),
        "max_angle_spread_rad": float(spread.max()),
        "synchronous": bool(complete and not slips.any()),
        "weight_zones_percent": zones,
        "activation_time_s": t_act,
        "window_s": float(t[-1]),
        "units": {"trajectory_complete": "whether the state stayed finite and within the model's bounds (plant.limits) "
                                         "over the whole window; false: the run diverged and ended early",
                  "nadir": "rad/s", "stability_time_s": "s", "df_percent": "%", "hops": "lines",
                  "pole_slips": f"times delta_i - delta_{scenario.reference} reached the next whole turn (within 1 rad) from the pole it was at; synchronous: none",
                  "max_angle_spread_rad": "rad, max over t and i of |delta_i - delta_COI|",
                  "weight_zones_percent": f"% of the IIWFedAvg weight of {generator_runs(controlled_gens, gens)} within 2 hops (W_close), 3-4 (W_mod), 5 or more (W_far) of the fault bus"},
    }
    out["trajectory_complete"] = complete
    extra = ess_metrics(t, delta, omega, p_u if p_ess is None else p_ess[:n], None if soc is None else soc[:n],
                        scenario, case)
    for g, row in extra.pop("generators").items():
        out["generators"][g].update(row)
    out["units"].update(extra.pop("units"))
    out.update(extra)
    return out


def ess_metrics(t: np.ndarray, delta: np.ndarray, omega: np.ndarray, p_applied: np.ndarray, soc: np.ndarray | None,
                scenario: Scenario, case: Case) -> dict:
    """The ESS and synchronism figures over the window's samples given (k = 0..K, the last
    one at the window's end; the power of step k is held over [t_k, t_{k+1}), so the steps
    inside the window are 0..K-1): per generator ``ess_energy_pu_s`` (integral of |P| dt),
    ``ess_energy_mwh`` (at the case's base), ``ess_peak_pu``, ``ess_steady_pu`` (mean |P| over
    the window's last ``STEADY_TAIL_S``), ``ess_soc_end`` (SOC at the window's end: None
    without ratings or without an energy capacity), ``sync_time_s``; system: the sums of the
    energies and the largest peak over the generators with an agent, the time to synchronism
    (the largest of theirs), whether ratings applied."""
    ps, gens, ref = scenario.plant, scenario.generators, scenario.reference_index
    agents = generator_runs(scenario.agents, gens)  # G2..G10 on IEEE 39; G1..G24, G26..G46 on NPCC
    held = p_applied[:-1]
    energy = metrics.ess_energy(held, ps.dt)
    mwh = metrics.pu_s_to_mwh(energy, case.base_mva)
    peak = metrics.ess_peak(held)
    steady = metrics.ess_steady(held, ps.dt)
    sync = metrics.synchronism_time(t, delta, omega, scenario.activation_time, ps.stability_band, ref)
    soc_end = [None if soc is None or not math.isfinite(soc[-1, i]) else float(soc[-1, i]) for i in range(len(gens))]
    controlled = np.array([gens.index(g) for g in scenario.agents])
    tail = min(metrics.STEADY_TAIL_S, len(held) * ps.dt)
    return {
        "generators": {
            g: {"ess_energy_pu_s": float(energy[i]), "ess_energy_mwh": float(mwh[i]), "ess_peak_pu": float(peak[i]),
                "ess_steady_pu": float(steady[i]), "ess_soc_end": soc_end[i], "sync_time_s": float(sync[i])}
            for i, g in enumerate(gens)
        },
        "ess_rated": scenario.ess is not None,
        "ess_energy_pu_s": float(energy[controlled].sum()),
        "ess_energy_mwh": float(mwh[controlled].sum()),
        "ess_peak_pu": float(peak[controlled].max()),
        "ess_steady_pu": float(steady[controlled].max()),
        "time_to_synchronism_s": float(sync[controlled].max()),
        "units": {"ess_energy_pu_s": "pu s, integral of |P_ESS| dt over the window (system: sum over "
                                     f"{agents})",
                  "ess_energy_mwh": f"MWh, ess_energy_pu_s x {case.base_mva:g} MVA / 3600",
                  "ess_peak_pu": f"pu, max |P_ESS| over the window (system: max over {agents})",
                  "ess_steady_pu": f"pu, mean |P_ESS| over the last {tail:g} s of the window (system: max over "
                                   f"{agents})",
                  "ess_soc_end": "fraction of the energy capacity at the window's end (null: unlimited)",
                  "sync_time_s": f"s from activation until |omega_i - omega_{scenario.reference}| stays within "
                                 f"{ps.stability_band:g} rad/s and no more pole slips (system: max over "
                                 f"{agents}, time_to_synchronism_s)"},
    }


def generator_runs(names, order=None) -> str:
    """Generator names as runs of neighbours in ``order`` (the case's generators; default
    ``names`` themselves): ``G2..G10`` for IEEE 39's agents, ``G1..G24, G26..G46`` for NPCC's
    (G25 the reference), ``G1, G3..G5``; a name alone where its neighbours are not among them.
    The same text as ``span`` wherever the names are one run."""
    names = list(names)
    order = list(names if order is None else order)
    index = {g: i for i, g in enumerate(order)}
    if not names or any(g not in index for g in names):
        return ", ".join(names)
    runs: list[list[str]] = []
    for g in sorted(dict.fromkeys(names), key=index.__getitem__):
        if runs and index[g] == index[runs[-1][-1]] + 1:
            runs[-1].append(g)
        else:
            runs.append([g])
    return ", ".join(r[0] if len(r) == 1 else f"{r[0]}..{r[-1]}" for r in runs)


def slip_text(metrics: dict) -> str:
    """``none``, or the generators that slipped poles and how many, neighbours with the same
    count run together: ``G9 37``, ``G2 2, G3..G10 1``."""
    parts = []
    for n, group in groupby(metrics["generators"].items(), key=lambda gm: gm[1].get("pole_slips", 0)):
        names = [g for g, _ in group]
        if n:
            parts.append(f"{names[0]} {n}" if len(names) == 1 else f"{names[0]}..{names[-1]} {n}")
    return ", ".join(parts) or "none"


def deployed_models(stats: dict[str, dict], gens) -> dict[str, int]:
    """{Gi: the entry of ``model.npz``'s per-client models its agent ran, -1 the global model}
    from the execution's agent counters (``model_entry``); empty unless some agent ran a
    model of its own (a run of a single-model strategy has no ``models`` in its metrics)."""
    entries = {gen_of(name): s["model_entry"] for name, s in stats.items()
               if gen_of(name) is not None and isinstance(s.get("model_entry"), int) and "mode" in s}
    return {g: entries[g] for g in gens if g in entries} if any(e >= 0 for e in entries.values()) else {}


def finish_run_dir(path: Path, scenario, case, events: list[dict], stats: dict[str, dict] | None = None,
                   cache: Path | None = None) -> dict:
    """Compute the metrics from the stored trajectory (with ``communication``, from the
    processes' counters ``stats``, see ``accounting``; with ``adversaries``, the clean model
    looked up in the model cache ``cache``, default the run directory's); write
    ``metrics.json`` and ``events.jsonl`` (events sorted by simulated time). Returns the
    metrics."""

    traj = read_trajectory(path)
    metrics = run_metrics(traj["t"], traj["delta"], traj["omega"], traj["p_u"], scenario, case, traj.get("p_ess"),
                          traj.get("soc"))
    metrics["control_steps"] = control_steps(traj["source"], traj["gens"], scenario.activation_step)
    clients = scenario.federation.clients if scenario.federation is not None else ()
    metrics["communication"] = communication(stats or {}, events, read_rounds_if_any(path), clients,
                                             metrics["control_steps"], scenario.deployment)
    entries = deployed_models(stats or {}, scenario.generators)
    if entries:
        metrics["models"] = entries
    if scenario.adversaries:  # absent without: a clean run's metrics.json stays what it was
        metrics["adversaries"] = adversary_metrics(scenario, path, metrics, read_rounds_if_any(path), cache)
    write_metrics(path, metrics)
    write_events(path / EVENTS_FILE, sorted(events, key=lambda e: e.get("t") or 0.0))
    write_provenance(path, provenance())
    return metrics
