"""AC power flow by Newton-Raphson in polar coordinates (dense; the 39-bus case is small)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fedgrid.plant.network import Case, bus_admittance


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
        return self.vm * np.exp(1j * self.va)


class PowerFlowError(RuntimeError):
    pass


def solve_power_flow(case: Case, tol: float = 1e-12, max_iter: int = 20) -> PowerFlowResult:
    """Newton-Raphson power flow; bus types and set-points from ``case`` (no Q limits,
    as MATPOWER's default). Mismatch tolerance ``tol`` in pu."""
    y = bus_admittance(case)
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
        v = vm * np.exp(1j * va)
        s = v * np.conj(y @ v)
        mis = np.concatenate([s.real[pvpq] - p_spec[pvpq], s.imag[pq] - q_spec[pq]])
        if np.max(np.abs(mis)) < tol:
            break
        if it == max_iter:
            raise PowerFlowError(f"no convergence after {max_iter} iterations (mismatch {np.max(np.abs(mis)):.3g} pu)")
        # dS/dVa and dS/dVm (MATPOWER's dSbus_dV).
        i_bus = y @ v
        diag_v = np.diag(v)
        ds_dva = 1j * diag_v @ np.conj(np.diag(i_bus) - y @ diag_v)
        ds_dvm = diag_v @ np.conj(y @ np.diag(v / vm)) + np.diag(np.conj(i_bus) * v / vm)
        jac = np.block([
            [ds_dva.real[np.ix_(pvpq, pvpq)], ds_dvm.real[np.ix_(pvpq, pq)]],
            [ds_dva.imag[np.ix_(pq, pvpq)], ds_dvm.imag[np.ix_(pq, pq)]],
        ])
        dx = np.linalg.solve(jac, -mis)
        va[pvpq] += dx[: len(pvpq)]
        vm[pq] += dx[len(pvpq):]
    v = vm * np.exp(1j * va)
    s_bus = v * np.conj(y @ v)
    s_load = case.p_load + 1j * case.q_load
    s_gen = s_bus[case.gen_bus] + s_load[case.gen_bus]
    return PowerFlowResult(vm=vm, va=va, s_gen=s_gen, losses=float(s_bus.real.sum()), iterations=it)
