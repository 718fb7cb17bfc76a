"""AC power flow by Newton-Raphson in polar coordinates (dense; the 39-bus case is small),
in portable arithmetic (the same bits on every CPU)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fedgrid.plant import portable_linalg
from fedgrid.plant.network import Case, bus_admittance
from fedgrid.plant.portable_linalg import cmatvec, complex_array
from fedgrid.plant.portable_math import polar, sincos_array


@dataclass(frozen=True)
class PowerFlowResult:
    """Solved bus voltages and the generator outputs they imply (all pu, angles rad)."""

    vm: np.ndarray  # [n_bus]
    va: np.ndarray  # [n_bus], rad
    s_gen: np.ndarray  # complex [n_gen], paper order, generator output P + jQ
    losses: float  # pu, total active-power losses
    iterations: int

    @property
    def voltage(self) -> np.ndarray:
        """``vm e^(j va)`` [n_bus] (complex, portable sin/cos)."""
        return polar(self.vm, self.va)


class PowerFlowError(RuntimeError):
    pass


@njit(cache=True, error_model="numpy")
def _jacobian(g, b, vr, vi, ir, ii, cs, sn):
    """MATPOWER's ``dSbus_dV`` in real arithmetic: (dP/dVa, dQ/dVa, dP/dVm, dQ/dVm) [n, n],
    with ``V = vr + j vi``, ``I = Y V = ir + j ii``, ``V / |V| = cs + j sn``:
    ``dS/dVa = j diag(V) conj(diag(I) - Y diag(V))``,
    ``dS/dVm = diag(V) conj(Y diag(V / |V|)) + diag(conj(I) V / |V|)``."""
    n = g.shape[0]
    dp_da = np.empty((n, n))
    dq_da = np.empty((n, n))
    dp_dm = np.empty((n, n))
    dq_dm = np.empty((n, n))
    for i in range(n):
        for k in range(n):
            wr = -(g[i, k] * vr[k] - b[i, k] * vi[k])  # -(Y_ik V_k)
            wi = -(g[i, k] * vi[k] + b[i, k] * vr[k])
            br = g[i, k] * cs[k] - b[i, k] * sn[k]  # Y_ik V_k / |V_k|
            bi = g[i, k] * sn[k] + b[i, k] * cs[k]
            pm = vr[i] * br + vi[i] * bi
            qm = vi[i] * br - vr[i] * bi
            if i == k:
                wr = wr + ir[i]
                wi = wi + ii[i]
                pm = pm + (ir[i] * cs[i] + ii[i] * sn[i])
                qm = qm + (ir[i] * sn[i] - ii[i] * cs[i])
            dp_da[i, k] = vr[i] * wi - vi[i] * wr
            dq_da[i, k] = vr[i] * wr + vi[i] * wi
            dp_dm[i, k] = pm
            dq_dm[i, k] = qm
    return dp_da, dq_da, dp_dm, dq_dm


def _injections(g, b, vm, va):
    """(V parts, I parts, S = V conj(I) parts, V / |V| parts) at (vm, va), fixed-order sums."""
    sn, cs = sincos_array(va)
    vr, vi = vm * cs, vm * sn
    ir, ii = cmatvec(g, b, vr, vi)
    p = vr * ir + vi * ii
    q = vi * ir - vr * ii
    return vr, vi, ir, ii, p, q, cs, sn


def solve_power_flow(case: Case, tol: float = 1e-12, max_iter: int = 20) -> PowerFlowResult:
    """Newton-Raphson power flow; bus types and set-points from ``case`` (no Q limits,
    as MATPOWER's default). Mismatch tolerance ``tol`` in pu. Portable arithmetic (fixed-order
    products, ``plant.portable_linalg``'s LU, ``plant.portable_math``'s sin/cos): the same
    bits on every CPU."""
    y = bus_admittance(case)
    g, b = np.ascontiguousarray(y.real), np.ascontiguousarray(y.imag)
    slack = np.flatnonzero(case.bus_type == 3)
    pv = np.flatnonzero(case.bus_type == 2)
    pq = np.flatnonzero(case.bus_type == 1)
    vm = np.ones(case.n_bus)
    va = np.zeros(case.n_bus)
    vm[case.gen_bus] = case.v_set
    va[slack] = np.deg2rad(case.va_stored_deg[slack])
    p_spec = -case.p_load.copy()
    q_spec = -case.q_load.copy()
    np.add.at(p_spec, case.gen_bus, case.p_gen)
    pvpq = np.concatenate([pv, pq])
    for it in range(max_iter + 1):
        vr, vi, ir, ii, p, q, cs, sn = _injections(g, b, vm, va)
        mis = np.concatenate([p[pvpq] - p_spec[pvpq], q[pq] - q_spec[pq]])
        if np.max(np.abs(mis)) < tol:
            break
        if it == max_iter:
            raise PowerFlowError(f"no convergence after {max_iter} iterations (mismatch {np.max(np.abs(mis)):.3g} pu)")
        dp_da, dq_da, dp_dm, dq_dm = _jacobian(g, b, vr, vi, ir, ii, cs, sn)
        jac = np.block([
            [dp_da[np.ix_(pvpq, pvpq)], dp_dm[np.ix_(pvpq, pq)]],
            [dq_da[np.ix_(pq, pvpq)], dq_dm[np.ix_(pq, pq)]],
        ])
        dx = portable_linalg.solve(jac, -mis)
        va[pvpq] += dx[: len(pvpq)]
        vm[pq] += dx[len(pvpq):]
    vr, vi, ir, ii, p, q, cs, sn = _injections(g, b, vm, va)
    s_bus = complex_array(p, q)
    s_load = complex_array(case.p_load, case.q_load)
    s_gen = s_bus[case.gen_bus] + s_load[case.gen_bus]
    return PowerFlowResult(vm=vm, va=va, s_gen=s_gen, losses=float(s_bus.real.sum()), iterations=it)
