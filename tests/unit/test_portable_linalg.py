"""The fixed-order linear algebra (``plant.portable_linalg``) solves what LAPACK solves, and
the plant's set-up built on it (bus admittance, power flow, Kron reduction) is the network
numpy's complex algebra gives, to rounding."""

import numpy as np
import pytest

from fedgrid.plant import portable_linalg as pl
from fedgrid.plant.model import GridModel
from fedgrid.plant.network import bus_admittance, load_case
from fedgrid.plant.reduction import Topology

RNG = np.random.default_rng(7)


@pytest.mark.parametrize("n,m", [(1, 1), (5, 1), (40, 3), (120, 10)])
def test_solve_matches_lapack_real_and_complex(n, m):
    a = RNG.standard_normal((n, n)) + n * np.eye(n)
    b = RNG.standard_normal((n, m))
    assert np.allclose(pl.solve(a, b), np.linalg.solve(a, b), rtol=1e-12, atol=1e-13)
    ac = a + 1j * RNG.standard_normal((n, n))
    bc = b + 1j * RNG.standard_normal((n, m))
    assert np.allclose(pl.solve(ac, bc), np.linalg.solve(ac, bc), rtol=1e-12, atol=1e-13)
    assert np.allclose(pl.solve(ac, bc[:, 0]), np.linalg.solve(ac, bc[:, 0]), rtol=1e-12, atol=1e-13)


def test_pivoting_handles_a_zero_leading_entry_and_a_singular_matrix_raises():
    a = np.array([[0.0, 1.0], [1.0, 0.0]])
    assert np.array_equal(pl.solve(a, np.array([2.0, 3.0])), [3.0, 2.0])
    with pytest.raises(np.linalg.LinAlgError):
        pl.solve(np.ones((3, 3)), np.ones(3))
    with pytest.raises(np.linalg.LinAlgError):
        pl.inv(np.zeros((2, 2), dtype=complex))


def test_products_are_numpys_to_rounding():
    a = RNG.standard_normal((9, 13))
    x = RNG.standard_normal(13)
    assert np.allclose(pl.matvec(a, x), a @ x, rtol=1e-14, atol=1e-14)
    g, b = RNG.standard_normal((6, 6)), RNG.standard_normal((6, 6))
    xr, xi = RNG.standard_normal(6), RNG.standard_normal(6)
    re, im = pl.cmatvec(g, b, xr, xi)
    assert np.allclose(re + 1j * im, (g + 1j * b) @ (xr + 1j * xi), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("case_name", ["ieee39", "kundur", "npcc"])
def test_the_set_up_is_numpys_complex_algebra_to_rounding(case_name):
    """Bus admittance, machines and the Kron reduction (intact and under a bolted fault with a
    trip) against the same formulas in numpy's complex arithmetic and LAPACK's solve."""
    case = load_case(case_name)
    y = bus_admittance(case)
    ys = 1.0 / (case.r + 1j * case.x)
    t = case.tap * np.exp(1j * case.shift_rad)
    ref = np.zeros_like(y)
    on = case.branch_on
    f, tb = case.f_bus[on], case.t_bus[on]
    np.add.at(ref, (f, f), ((ys + 0.5j * case.b) / (t * np.conj(t)))[on])
    np.add.at(ref, (tb, tb), (ys + 0.5j * case.b)[on])
    np.add.at(ref, (f, tb), (-ys / np.conj(t))[on])
    np.add.at(ref, (tb, f), (-ys / t)[on])
    ref[np.diag_indices(case.n_bus)] += case.g_shunt + 1j * case.b_shunt
    assert np.allclose(y, ref, rtol=1e-13, atol=1e-12)
    model = GridModel.from_case(case)
    mach = model.machines
    v = model.power_flow.vm * np.exp(1j * model.power_flow.va)
    vt = v[case.gen_bus]
    e = vt + 1j * case.xd_prime * np.conj(model.power_flow.s_gen / vt)
    assert np.allclose(mach.e_internal, np.abs(e), rtol=1e-14) and np.allclose(mach.delta0, np.angle(e), atol=1e-14)
    bus = int(case.gen_bus[1])
    for topo in (Topology(), Topology().with_fault(int(case.f_bus[0]), None).with_trips([2]),
                 Topology().with_fault(bus, 0.01 + 0.02j)):
        assert np.allclose(model.coupling(topo)[0] + 1j * model.coupling(topo)[1],
                           np.outer(mach.e_internal, mach.e_internal) * _numpy_kron(case, mach, topo),
                           rtol=1e-11, atol=1e-11)


def _numpy_kron(case, mach, topology):
    """The Kron reduction as numpy and LAPACK compute it (the former ``reduced_admittance``)."""
    on = case.branch_on.copy()
    on[list(topology.tripped)] = False
    y_bb = bus_admittance(case, on)
    y_bb[np.diag_indices(case.n_bus)] += mach.y_load
    y_gen = 1.0 / (1j * case.xd_prime)
    np.add.at(y_bb, (case.gen_bus, case.gen_bus), y_gen)
    y_gb = np.zeros((case.n_gen, case.n_bus), dtype=complex)
    y_gb[np.arange(case.n_gen), case.gen_bus] = -y_gen
    keep = np.ones(case.n_bus, dtype=bool)
    for b, z in topology.faults:
        if z is None:
            keep[b] = False
        else:
            y_bb[b, b] += 1.0 / z
    return np.diag(y_gen) - y_gb[:, keep] @ np.linalg.solve(y_bb[np.ix_(keep, keep)], y_gb[:, keep].T)
