"""The paper's metrics (Section IV-D) as pure functions of a trajectory and the network.

Conventions (docs/ARCHITECTURE.md, "Model conventions"): omega in rad/s; the metrics window is ``t in [0, T]``; the
stability time counts from controller activation; DF counts the samples from activation to
the end of the window.
"""

from __future__ import annotations

import math

import numpy as np

from fedgrid.plant.network import Case
from fedgrid.plant.portable_linalg import matvec

INF = math.inf


def rocof(omega: np.ndarray, dt: float) -> np.ndarray:
    """Backward difference ``(omega(k) - omega(k-1)) / dt`` along axis 0 (rad/s^2); 0 at k=0."""
    out = np.zeros_like(omega)
    out[1:] = np.diff(omega, axis=0) / dt
    return out


def nadir(omega: np.ndarray) -> np.ndarray:
    """``max_t |omega_i(t)|`` per generator (rad/s) over the samples given."""
    return np.max(np.abs(omega), axis=0)


def stability_time(t: np.ndarray, omega: np.ndarray, t_activation: float, band: float = 0.01) -> np.ndarray:
    """Seconds from activation until |omega_i| <= band for good; inf if it is outside the band
    at the last sample. 0 if it never leaves the band after activation. A non-finite sample
    counts as outside the band."""
    after = t >= t_activation - 1e-9
    out = np.empty(omega.shape[1])
    for i in range(omega.shape[1]):
        outside = np.flatnonzero(after & ~(np.abs(omega[:, i]) <= band))  # a non-finite sample is outside
        if outside.size == 0:
            out[i] = 0.0
        elif outside[-1] == len(t) - 1:
            out[i] = INF
        else:
            out[i] = t[outside[-1] + 1] - t_activation
    return out


def system_stability_time(per_gen: np.ndarray) -> float:
    """Mean over the generators given; inf if any is inf."""
    return INF if np.any(np.isinf(per_gen)) else float(np.mean(per_gen))


def filtered_rocof(rocof_samples: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """First-order low-pass ``y(k) = (1 - a) y(k-1) + a x(k)``, ``a = dt / (tau + dt)``, y(-1) = 0."""
    a = dt / (tau + dt)
    y = np.empty_like(rocof_samples)
    prev = np.zeros(rocof_samples.shape[1:])
    for k in range(rocof_samples.shape[0]):
        prev = (1.0 - a) * prev + a * rocof_samples[k]
        y[k] = prev
    return y


def destabilizing_fraction(p_u: np.ndarray, rocof_samples: np.ndarray, dt: float, tau: float, start: int) -> np.ndarray:
    """DF_i in percent: share of samples k >= start with sign(P_u,i(k)) = sign(filtered RoCoF_i(k)).

    The filter runs over the whole record; the count starts at ``start`` (activation)."""
    filt = filtered_rocof(rocof_samples, dt, tau)[start:]
    same = np.sign(p_u[start:]) == np.sign(filt)
    return 100.0 * np.mean(same, axis=0)


def bus_graph(case: Case):
    """Undirected graph of MATPOWER bus numbers, one edge per line or transformer in service."""
    import networkx as nx  # heavy: only the tables of hop distances need it, not every process that imports metrics

    g = nx.Graph()
    g.add_nodes_from(int(b) for b in case.bus_ids)
    for f, t, on in zip(case.f_bus, case.t_bus, case.branch_on):
        if on:
            g.add_edge(int(case.bus_ids[f]), int(case.bus_ids[t]))
    return g


def hop_distances(case: Case, from_bus: int) -> dict[str, int]:
    """BFS hop count from ``from_bus`` to each generator's bus on the intact network."""
    import networkx as nx

    dist = nx.single_source_shortest_path_length(bus_graph(case), from_bus)
    return {g: dist[int(case.bus_ids[b])] for g, b in zip(case.gen_names, case.gen_bus)}


def inertia_weights(inertia: dict[str, float]) -> dict[str, float]:
    """IIWFedAvg weights ``w_i = H_i / sum_j H_j`` over the participants given."""
    total = sum(inertia.values())
    return {g: h / total for g, h in inertia.items()}


def weight_zones(hops: dict[str, int], weights: dict[str, float]) -> dict[str, float]:
    """Weight budget by distance to the fault: close <= 2 hops, mod 3-4, far >= 5."""
    zones = {"W_close": 0.0, "W_mod": 0.0, "W_far": 0.0}
    for g, w in weights.items():
        h = hops[g]
        zones["W_close" if h <= 2 else "W_mod" if h <= 4 else "W_far"] += w
    return zones


def angle_spread_from_coi(delta: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """``max_i |delta_i - delta_COI|`` per sample (rad); COI weighted by inertia (a
    fixed-order sum, not BLAS: the same bits on every CPU)."""
    coi = matvec(np.ascontiguousarray(delta, dtype=float), np.ascontiguousarray(inertia, dtype=float)) / inertia.sum()
    return np.max(np.abs(delta - coi[:, None]), axis=1)


SLIP_MARGIN_RAD = 1.0  # a slip is counted once the angle is this close to the next pole


def pole_slips(delta: np.ndarray, ref: int = 0) -> np.ndarray:
    """Pole slips per machine against machine ``ref`` (the reference machine; on IEEE 39 G1,
    the equivalent of the external system, H = 500 s), from the rotor angles ``delta`` [N, n]
    (rad).

    ``theta_i = (delta_i - delta_ref)`` less its first value; the machine sits at pole 0. A
    slip is counted, and the machine moves to pole k +- 1, each time ``theta_i`` comes within
    ``SLIP_MARGIN_RAD`` of the next whole turn, ``2 pi (k +- 1)``. So a machine (or a group)
    that falls out of step and back in one pole further on counts 1; one that slips 30 poles
    ahead and is wound 26 back counts 56; a swing that comes back, even from beyond pi (up to
    ``2 pi - SLIP_MARGIN_RAD``), counts 0. Integers, 0 for the reference.
    """
    theta = _relative_angles(delta, ref)
    out = np.zeros(delta.shape[1], dtype=int)
    for i in _far_swingers(theta):
        out[i] = len(_slip_samples(theta[:, i]))
    return out


def _relative_angles(delta: np.ndarray, ref: int) -> np.ndarray:
    """``(delta_i - delta_ref)`` less its first value (rad) [N, n]."""
    theta = delta - delta[:, [ref]]
    return theta - theta[0]


def _far_swingers(theta: np.ndarray) -> np.ndarray:
    """The machines whose relative angle got within ``SLIP_MARGIN_RAD`` of a whole turn."""
    return np.flatnonzero(np.abs(theta).max(axis=0) >= 2.0 * np.pi - SLIP_MARGIN_RAD)


def _slip_samples(theta_i: np.ndarray) -> list[int]:
    """The samples at which ``pole_slips`` counts a slip of one machine (one entry per slip)."""
    reach = 2.0 * np.pi - SLIP_MARGIN_RAD
    pole, out = 0, []
    for k, x in enumerate(theta_i):
        while x - 2.0 * np.pi * pole >= reach:
            pole = pole + 1
            out.append(k)
        while x - 2.0 * np.pi * pole <= -reach:
            pole = pole - 1
            out.append(k)
    return out


def last_slip_sample(delta: np.ndarray, ref: int = 0) -> np.ndarray:
    """Per machine, the sample at which its last pole slip (as ``pole_slips`` counts them)
    was counted; -1 for a machine that did not slip."""
    theta = _relative_angles(delta, ref)
    out = np.full(delta.shape[1], -1, dtype=int)
    for i in _far_swingers(theta):
        samples = _slip_samples(theta[:, i])
        if samples:
            out[i] = samples[-1]
    return out


def synchronism_time(t: np.ndarray, delta: np.ndarray, omega: np.ndarray, t_activation: float, band: float,
                     ref: int = 0) -> np.ndarray:
    """Time to synchronism per machine (s from activation) [n]: until its speed relative to the
    reference, ``|omega_i - omega_ref|``, stays within ``band`` (rad/s) for good and it slips
    no more poles against the reference. The later of the sample after its last one outside
    the band from activation (the ``stability_time`` rule on the relative speed) and the sample
    of its last pole slip; inf if outside the band at the last sample; 0 for the reference."""
    rel = omega - omega[:, [ref]]
    out = stability_time(t, rel, t_activation, band)
    last = last_slip_sample(delta, ref)
    for i in np.flatnonzero(last >= 0):
        out[i] = max(out[i], max(t[last[i]] - t_activation, 0.0))
    return out


# ---------------------------------------------------------------------------------------------
# The ESS's figures, from the power it delivered: ``p[k]`` held over [t_k, t_{k+1}) for the
# steps k = 0..K-1 inside the window [0, K dt] (pu; positive: injected, the store discharges).

STEADY_TAIL_S = 10.0  # the steady ESS set-point is the mean |P| over this last part of the window


def ess_energy(p_held: np.ndarray, dt: float) -> np.ndarray:
    """``integral |P_i| dt`` over the steps given (pu·s) [n]: the energy the ESS moved, either
    way (exact for the zero-order hold)."""
    return np.abs(p_held).sum(axis=0) * dt


def ess_peak(p_held: np.ndarray) -> np.ndarray:
    """``max_k |P_i(k)|`` (pu) [n]; 0 over no steps."""
    return np.abs(p_held).max(axis=0) if len(p_held) else np.zeros(p_held.shape[1])


def ess_steady(p_held: np.ndarray, dt: float, tail_s: float = STEADY_TAIL_S) -> np.ndarray:
    """Mean ``|P_i|`` (pu) [n] over the last ``tail_s`` seconds of the steps given (all of them
    when there are fewer): the set-point the ESS still holds at the end, its steady bias."""
    n = min(len(p_held), max(1, int(round(tail_s / dt))))  # noqa: RUF046
    return np.abs(p_held[len(p_held) - n:]).mean(axis=0) if len(p_held) else np.zeros(p_held.shape[1])


def pu_s_to_mwh(energy_pu_s, base_mva: float):
    """pu·s on a base of ``base_mva`` MVA to MWh: ``E * base_MVA / 3600``."""
    return energy_pu_s * base_mva / 3600.0
