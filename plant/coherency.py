"""Topology maths of a case at its pre-fault operating point: synchronizing coefficients,
electrical distances (between machines, from machines to buses; the closeness) and
slow-coherency areas (pure functions of the case). K, the distances and the closeness (what
the ``coupling`` and ``closeness`` strategies weigh by) in portable arithmetic
(``plant.portable_math``, ``plant.portable_linalg``: the same bits on every CPU); the slow
coherency's eigenvectors by LAPACK (``eigh``, CPU-dependent in the last bits: they decide
only the discrete areas, by the largest entry of each row).

Units: angles in rad, powers in pu on the case's base, impedances and admittances in pu,
``M_i = 2 H_i / omega_s`` in pu power s^2 / rad, eigenvalues of ``M^-1 K`` in rad^2 / s^2 (the
squares of the modes' angular frequencies).

Linearization (the swing equation of ``plant/dynamics.py``): ``P_e,i = sum_k C_ik cos(d_ik)
+ S_ik sin(d_ik)``, ``(C, S) = E_i E_k (G_ik, B_ik)`` of the Kron-reduced admittance
``Y = G + jB`` between the internal EMFs, ``d_ik = delta_i - delta_k``. About the operating
point ``M d2(Dd)/dt2 = -K Dd`` (damping and control left out) with the Jacobian
``K = dP_e / d delta``:

    K_ij = -E_i E_j (B_ij cos d_ij - G_ij sin d_ij)      (i != j)
    K_ii = -sum_{j != i} K_ij

The off-diagonal synchronizing power coefficient between i and j is ``-K_ij`` (positive for
an inductive tie, B_ij > 0); every row of K sums to zero (the common mode, all angles moved
together, has eigenvalue 0); K is symmetric when the reduced network is lossless (G_ij = 0
off the diagonal) and nearly so otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fedgrid.plant import portable_linalg
from fedgrid.plant.dynamics import OMEGA_S
from fedgrid.plant.network import Case, bus_admittance
from fedgrid.plant.portable_linalg import complex_array
from fedgrid.plant.portable_math import modulus, sincos_array
from fedgrid.plant.powerflow import solve_power_flow
from fedgrid.plant.reduction import Topology, init_machines, reduced_admittance


@dataclass(frozen=True)
class PreFaultNetwork:
    """The machines and the reduced network of a case at its operating point (intact topology)."""

    gen_names: tuple[str, ...]
    e_internal: np.ndarray  # |E'| pu [n_gen]
    delta0: np.ndarray  # rad [n_gen]
    y_reduced: np.ndarray  # complex pu [n_gen, n_gen], Kron-reduced to the internal EMF nodes
    inertia_m: np.ndarray  # M_i = 2 H_i / omega_s, pu power s^2 / rad [n_gen]


def pre_fault_network(case: Case) -> PreFaultNetwork:
    """Power flow, classical machines and Kron reduction of ``case`` without fault or trip."""
    pf = solve_power_flow(case)
    machines = init_machines(case, pf)
    y = reduced_admittance(case, machines, Topology())
    return PreFaultNetwork(case.gen_names, machines.e_internal, machines.delta0, y, 2.0 * case.inertia_s / OMEGA_S)


def synchronizing_matrix(e_internal: np.ndarray, delta: np.ndarray, y_reduced: np.ndarray) -> np.ndarray:
    """K = dP_e/d delta [n_gen, n_gen] in pu power per rad at the angles ``delta`` (rad), from
    the EMF magnitudes (pu) and the reduced admittance (pu); the module docstring has the
    equation and its signs."""
    ee = np.outer(e_internal, e_internal)
    d = delta[:, None] - delta[None, :]
    sin_d, cos_d = sincos_array(np.ascontiguousarray(d))
    k = -ee * (y_reduced.imag * cos_d - y_reduced.real * sin_d)
    np.fill_diagonal(k, 0.0)
    np.fill_diagonal(k, -k.sum(axis=1))
    return k


def synchronizing_coefficients(case: Case) -> np.ndarray:
    """K of ``case`` at its pre-fault operating point (pu power per rad), generator order."""
    net = pre_fault_network(case)
    return synchronizing_matrix(net.e_internal, net.delta0, net.y_reduced)


def lossless_part(k: np.ndarray) -> np.ndarray:
    """K of the same network without its transfer conductances (pu power per rad): the
    symmetric part of K off the diagonal, K_ij = -E_i E_j B_ij cos d_ij (the G_ij sin d_ij
    terms are antisymmetric), and K_ii = -sum_{j != i} K_ij. Symmetric with zero row sums:
    the linearization slow coherency is defined on (Winkelman et al. 1981 take the network
    lossless)."""
    out = 0.5 * (k + k.T)
    np.fill_diagonal(out, 0.0)
    np.fill_diagonal(out, -out.sum(axis=1))
    return out


def coupling_strength(k: np.ndarray) -> np.ndarray:
    """s_i = sum_{j != i} |K_ij| (pu power per rad): how strongly machine i is tied to every
    other one (equal to K_ii when every synchronizing coefficient is positive)."""
    off = np.abs(k)
    np.fill_diagonal(off, 0.0)
    return off.sum(axis=1)


def thevenin_distance(y_reduced: np.ndarray) -> np.ndarray:
    """Electrical distance D_ij = |Z_ii + Z_jj - 2 Z_ij| (pu) with Z = Y^-1 the impedance
    matrix of the reduced network (the internal EMF nodes against ground): the magnitude of
    the Thevenin impedance seen between nodes i and j (Cotilla-Sanchez, Hines, Barrows,
    Blumsack, IEEE Systems Journal 6(4), 2012; on a resistive network it is Klein and
    Randic's resistance distance, J. Math. Chem. 12, 1993). Symmetric for a symmetric Y,
    zero on the diagonal."""
    z = portable_linalg.inv(y_reduced)
    dz = np.diag(z)
    return modulus(dz[:, None] + dz[None, :] - z - z.T)


def augmented_impedance(case: Case) -> np.ndarray:
    """Z [n_bus + n_gen, n_bus + n_gen] (pu): the inverse of the augmented admittance matrix
    of the intact network at the operating point (the buses with the loads as constant
    admittances, then one internal node per machine behind ``j x'_d``: the network that
    ``reduced_admittance`` reduces). Its internal-node block is the inverse of the reduced Y
    (the inverse of a Schur complement is the block of the inverse)."""
    pf = solve_power_flow(case)
    machines = init_machines(case, pf)
    n, g = case.n_bus, case.n_gen
    y_gen = complex_array(np.zeros(g), -1.0 / case.xd_prime)  # 1 / (j x'_d)
    internal = n + np.arange(g)
    y = np.zeros((n + g, n + g), dtype=complex)
    y[:n, :n] = bus_admittance(case)
    y[np.arange(n), np.arange(n)] += machines.y_load
    np.add.at(y, (case.gen_bus, case.gen_bus), y_gen)
    y[internal, internal] = y_gen
    y[internal, case.gen_bus] = -y_gen
    y[case.gen_bus, internal] = -y_gen
    return portable_linalg.inv(y)


def bus_distance(case: Case) -> np.ndarray:
    """Electrical distance [n_gen, n_bus] (pu) from each machine's internal EMF node i to
    every bus b, ``|Z_ii + Z_bb - 2 Z_ib|`` of ``augmented_impedance`` (the Thevenin
    distance of ``thevenin_distance``, between a machine and a bus)."""
    z = augmented_impedance(case)
    n = case.n_bus
    internal = n + np.arange(case.n_gen)
    dz = np.diag(z)
    return modulus(dz[internal][:, None] + dz[None, :n] - z[internal, :n] - z[:n, internal].T)


def electrical_closeness(case: Case) -> np.ndarray:
    """c_i = 1 / mean_b D_ib (1/pu) over every bus b of the case (``bus_distance``): how
    close, electrically, machine i is to a fault at a bus drawn at random."""
    return 1.0 / bus_distance(case).mean(axis=1)


def slow_modes(inertia_m: np.ndarray, k: np.ndarray, n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n_modes`` slowest modes of ``M d2x/dt2 = -K x`` for a symmetric K (the lossless
    part, ``lossless_part``): (eigenvalues of M^-1 K in rad^2/s^2, ascending, [n_modes];
    their right eigenvectors as unit 2-norm columns [n_gen, n_modes]). M^-1 K is similar to
    the symmetric M^-1/2 K M^-1/2, so the eigenvalues are real; with K's zero row sums the
    first is the common mode (all machines together), eigenvalue 0."""
    n = len(inertia_m)
    if not 1 <= n_modes <= n:
        raise ValueError(f"between 1 and {n} modes for {n} machines, not {n_modes}")
    if not np.allclose(k, k.T, rtol=0.0, atol=1e-12 * max(1.0, float(np.max(np.abs(k))))):
        raise ValueError("slow modes need a symmetric K (take its lossless part)")
    root = np.sqrt(inertia_m)
    lam, u = np.linalg.eigh(k / root[:, None] / root[None, :])
    v = u[:, :n_modes] / root[:, None]
    return lam[:n_modes], v / np.linalg.norm(v, axis=0)


def reference_machines(v: np.ndarray) -> list[int]:
    """The r reference machines of a slow eigenbasis ``v`` [n_gen, r]: Gaussian elimination
    with complete pivoting on V^T, each pivot's column (largest |entry| of what remains, the
    first such in row-major order on a tie) is a reference machine. In pivot order."""
    a = np.array(v.T, dtype=float)  # r x n
    r, n = a.shape
    rows, cols = list(range(r)), list(range(n))
    refs = []
    for _ in range(r):
        sub = np.abs(a[np.ix_(rows, cols)])
        i, j = np.unravel_index(int(np.argmax(sub)), sub.shape)
        p, q = rows[i], cols[j]
        if a[p, q] == 0.0:
            raise ValueError("the slow eigenbasis is rank deficient")
        refs.append(q)
        rows.remove(p)
        cols.remove(q)
        for row in rows:
            a[row] -= (a[row, q] / a[p, q]) * a[p]
    return refs


def assign_areas(v: np.ndarray, refs: list[int]) -> np.ndarray:
    """Area of each machine [n_gen] (int): the column of its largest entry in L = V V_ref^-1
    (V_ref: the rows of ``v`` of the reference machines ``refs``), areas numbered in the order
    of their reference machine in the case (the reference machine with the lowest index is
    area 0). Each reference machine is in its own area (its row of L is a unit vector)."""
    ordered = sorted(refs)
    lmat = portable_linalg.solve(np.ascontiguousarray(v[ordered, :].T), np.ascontiguousarray(v.T)).T  # V V_ref^-1
    return np.argmax(lmat, axis=1)


def slow_coherency_areas(case: Case, n_areas: int) -> dict[str, int]:
    """Generator name -> area 0..n_areas-1 of the slow-coherency grouping of ``case`` at its
    pre-fault operating point: the n_areas slowest modes of M^-1 K (K's lossless part,
    the common mode included), reference machines by complete pivoting on V^T, each machine to the area of
    its largest entry in V V_ref^-1; areas numbered in the order of their reference machine
    in the case (Chow, Time-Scale Modeling of Dynamic Networks with Applications to Power
    Systems, 1982; Winkelman, Chow, Bowler, Avramovic, Kokotovic, IEEE TPAS 100(7), 1981;
    Chow (ed.), Power System Coherency and Model Reduction, Springer 2013). ValueError (one
    line) unless 1 <= n_areas <= n_gen."""
    net = pre_fault_network(case)
    k = synchronizing_matrix(net.e_internal, net.delta0, net.y_reduced)
    _, v = slow_modes(net.inertia_m, lossless_part(k), n_areas)
    areas = assign_areas(v, reference_machines(v))
    return {g: int(a) for g, a in zip(case.gen_names, areas)}
