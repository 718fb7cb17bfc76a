"""Classical machine initialisation and Kron reduction to the generator internal nodes.

The augmented network has the n_bus buses plus one internal node per generator, tied to its
terminal bus by ``1 / (j x'_d)``. Loads are constant admittances taken from the power-flow
voltages. A three-phase fault at a bus either grounds it (bolted: the bus is removed, its
voltage is zero) or adds the fault admittance ``1 / Z_f`` at it. Kron reduction eliminates
every bus and leaves the [n_gen, n_gen] admittance seen by the internal EMFs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fedgrid.plant.network import Case, bus_admittance
from fedgrid.plant.portable_linalg import SingularMatrix, complex_array, lu_solve_complex
from fedgrid.plant.portable_math import atan2_array, cabs_array, sincos_array
from fedgrid.plant.powerflow import PowerFlowResult


@dataclass(frozen=True)
class Topology:
    """What is switched in the network: tripped branches and applied faults.

    ``faults`` maps a bus position to its fault impedance ``r + jx`` in pu, or None for a
    bolted fault.
    """

    tripped: frozenset[int] = frozenset()
    faults: tuple[tuple[int, complex | None], ...] = ()

    def with_fault(self, bus: int, impedance: complex | None) -> Topology:
        rest = tuple(f for f in self.faults if f[0] != bus)
        return Topology(self.tripped, tuple(sorted(rest + ((bus, impedance),), key=lambda f: f[0])))

    def without_fault(self, bus: int | None = None) -> Topology:
        return Topology(self.tripped, tuple(f for f in self.faults if bus is not None and f[0] != bus))

    def with_trips(self, branches) -> Topology:
        return Topology(self.tripped | frozenset(branches), self.faults)


@dataclass(frozen=True)
class MachineModel:
    """Classical model of the machines at the pre-fault operating point (pu, rad)."""

    e_internal: np.ndarray  # |E'| [n_gen]
    delta0: np.ndarray  # internal angle at the operating point, rad [n_gen]
    p_mech: np.ndarray  # P_m = P_e at the operating point [n_gen]
    y_load: np.ndarray  # complex constant load admittance per bus [n_bus]


def init_machines(case: Case, pf: PowerFlowResult) -> MachineModel:
    """E' behind x'_d from the generator outputs, P_m = P_g, loads as admittances
    (``conj(S) / |V|^2``, ``|V|`` = the power flow's ``vm``). Complex arithmetic as (re, im)
    pairs, ``|E'|`` and its angle by the portable ``cabs``/``atan2``: the same bits on every CPU."""
    sn, cs = sincos_array(pf.va[case.gen_bus])
    vm = pf.vm[case.gen_bus]
    vr, vi = vm * cs, vm * sn  # terminal voltage
    p, q = pf.s_gen.real, pf.s_gen.imag
    v2 = vm * vm
    cur_r, cur_i = (p * vr + q * vi) / v2, (p * vi - q * vr) / v2  # conj(S / V)
    e_r, e_i = vr - case.xd_prime * cur_i, vi + case.xd_prime * cur_r  # V + j x'_d I
    bus_v2 = pf.vm * pf.vm
    y_load = complex_array(case.p_load / bus_v2, -case.q_load / bus_v2)
    return MachineModel(e_internal=cabs_array(e_r, e_i), delta0=atan2_array(e_i, e_r), p_mech=pf.s_gen.real.copy(),
                        y_load=y_load)


@njit(cache=True, error_model="numpy")
def _kron(yr, yi, gen_pos, yg_i):
    """The reduced admittance (re, im) [n_gen, n_gen] of internal nodes tied to bus positions
    ``gen_pos`` (-1: the bus is removed, a bolted fault) through ``j yg_i`` (purely
    imaginary, ``yg_i = -1 / x'_d``): ``diag(y_g) - y_g,i y_g,k Z[pos_i, pos_k]``,
    ``Z = Y_bb^-1`` by one LU of ``Y_bb`` (its columns at the generators' buses)."""
    n, ng = yr.shape[0], gen_pos.shape[0]
    er = np.zeros((n, ng))
    ei = np.zeros((n, ng))
    for k in range(ng):
        if gen_pos[k] >= 0:
            er[gen_pos[k], k] = 1.0
    zr, zi, ok = lu_solve_complex(yr, yi, er, ei)
    out_r = np.zeros((ng, ng))
    out_i = np.zeros((ng, ng))
    for i in range(ng):
        out_i[i, i] = yg_i[i]
        if gen_pos[i] < 0:
            continue
        for k in range(ng):
            if gen_pos[k] < 0:
                continue
            # (j a)(j b) z = -a b z
            f = -(yg_i[i] * yg_i[k])
            out_r[i, k] = out_r[i, k] - f * zr[gen_pos[i], k]
            out_i[i, k] = out_i[i, k] - f * zi[gen_pos[i], k]
    return out_r, out_i, ok


def reduced_admittance(case: Case, machines: MachineModel, topology: Topology) -> np.ndarray:
    """Kron-reduced complex admittance [n_gen, n_gen] between the internal EMFs (portable:
    the fixed-order complex LU of ``plant.portable_linalg``)."""
    on = case.branch_on.copy()
    on[list(topology.tripped)] = False
    y_bb = bus_admittance(case, on)
    y_bb[np.diag_indices(case.n_bus)] += machines.y_load
    yg_i = -1.0 / case.xd_prime  # 1 / (j x'_d) = -j / x'_d
    np.add.at(y_bb, (case.gen_bus, case.gen_bus), complex_array(np.zeros(case.n_gen), yg_i))
    keep = np.ones(case.n_bus, dtype=bool)
    for bus, z in topology.faults:
        if z is None:
            keep[bus] = False
        else:
            den = z.real * z.real + z.imag * z.imag
            y_bb[bus, bus] += complex(z.real / den, -z.imag / den)  # 1 / Z_f
    position = np.cumsum(keep) - 1
    gen_pos = np.where(keep[case.gen_bus], position[case.gen_bus], -1).astype(np.int64)
    y_bb = y_bb[np.ix_(keep, keep)]
    out_r, out_i, ok = _kron(np.ascontiguousarray(y_bb.real), np.ascontiguousarray(y_bb.imag), gen_pos,
                             np.ascontiguousarray(yg_i))
    if not ok:
        raise SingularMatrix("singular bus admittance")
    return complex_array(out_r, out_i)
