"""The classical model against an independent simulator: ANDES 2 (CURENT, GPL-3.0-or-later; a
test-only dependency of the `test` extra) with its GENCLS machines, on every shipped case
ANDES reads (Kundur, IEEE 14, NPCC, WECC)."""

from importlib import resources

import andes
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from fedgrid.plant.dynamics import OMEGA_S
from fedgrid.plant.network import load_case
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.scenario import grid_model, parse_scenario

T_FAULT, T_CLEAR, XF, DAMPING = 0.5, 0.75, 1e-4, 0.1


def andes_difference(case_name: str, fault: str, horizon: float = 5.0, andes_dt: float = 0.01):
    """fedgrid's open-loop classical trajectory of ``fault`` on ``case_name`` (RK4, 0.01 s)
    against ANDES's GENCLS (implicit trapezoid at ``andes_dt``) over ``horizon`` s: (t, max
    over machines of |d(delta_i - delta_1)| rad, of |d omega| rad/s, per sample; our largest
    |omega| rad/s)."""
    case = load_case(case_name)
    # ours: open loop at every machine (the reference machine keeps CPFL unless named)
    sc = parse_scenario({
        "name": "andes_check", "grid": {"case": case_name, "fault": {"name": fault}},
        "plant": {"horizon": horizon, "dt": 0.01, "damping": DAMPING, "fault_impedance": [0.0, XF]},
        "deployment": {"default": "none", "reference": "none"}})
    assert set(sc.deployment.values()) == {"none"}
    model = grid_model(sc)
    tr = run_scenario(sc, model).trajectory
    trips = [ev for ev in sc.events if ev.kind == "trip"]
    assert len(trips) == 1 and len(trips[0].lines) == 1
    bus_fault = next(ev.bus for ev in sc.events if ev.kind == "fault")
    k_trip = model.case.find_branch(*trips[0].lines[0])  # the first closed circuit, as Model.apply opens

    # ANDES: the same .raw (shipped unchanged in source/), one GENCLS per machine on the system base
    raw = resources.files(f"fedgrid.plant.data.{case_name}").joinpath("source", f"{case_name}.raw")
    ss = andes.load(str(raw), setup=False, no_output=True, default_config=True)
    # several units on one bus are one machine here (H summed, x'd in parallel): in ANDES too, one
    # static generator carrying their sum, the others out of service
    first: dict[int, int] = {}
    for i, bus in enumerate(ss.PV.bus.v):
        j = first.setdefault(int(bus), i)
        if j != i:
            for par in ("p0", "q0", "pmax", "pmin", "qmax", "qmin"):
                getattr(ss.PV, par).v[j] += getattr(ss.PV, par).v[i]
            ss.PV.u.v[i] = 0
    static = {int(b): g for mdl in (ss.PV, ss.Slack) for b, g, u in zip(mdl.bus.v, mdl.idx.v, mdl.u.v) if u}
    bus_vn = dict(zip((int(b) for b in ss.Bus.idx.v), ss.Bus.Vn.v))
    for i, name in enumerate(case.gen_names):
        bus = int(case.bus_ids[case.gen_bus[i]])
        ss.add("GENCLS", {"idx": name, "bus": bus, "gen": static[bus], "Sn": case.base_mva, "Vn": bus_vn[bus],
                          "fn": 60.0, "M": 2.0 * case.inertia_s[i],  # ANDES's M = 2H (s)
                          "D": DAMPING * OMEGA_S,  # pu power per pu speed = ours (per rad/s) * omega_s
                          "ra": 0.0, "xd1": case.xd_prime[i]})
    ss.add("Fault", {"idx": "F", "bus": bus_fault, "tf": T_FAULT, "tc": T_CLEAR, "xf": XF, "rf": 0.0})
    fb, tb = (int(case.bus_ids[case.f_bus[k_trip]]), int(case.bus_ids[case.t_bus[k_trip]]))
    line = [idx for idx, b1, b2, r, x in zip(ss.Line.idx.v, ss.Line.bus1.v, ss.Line.bus2.v, ss.Line.r.v, ss.Line.x.v)
            if {int(b1), int(b2)} == {fb, tb} and abs(r - case.r[k_trip]) < 1e-9 and abs(x - case.x[k_trip]) < 1e-9]
    assert line, (fb, tb)  # identical parallel circuits: the first in the file's order, as ours (the importer keeps it)
    ss.add("Toggle", {"idx": "T", "model": "Line", "dev": line[0], "t": T_CLEAR})
    ss.setup()
    ss.PQ.config.p2p = ss.PQ.config.p2i = ss.PQ.config.q2q = ss.PQ.config.q2i = 0.0
    ss.PQ.config.p2z = ss.PQ.config.q2z = 1.0  # constant impedance (ANDES's default too)
    ss.PFlow.config.tol = 1e-12
    assert ss.PFlow.run()
    cfg = ss.TDS.config
    cfg.tf, cfg.tstep, cfg.fixt, cfg.shrinkt, cfg.criteria, cfg.no_tqdm, cfg.tol = horizon, andes_dt, 1, 0, 0, 1, 1e-10
    assert ss.TDS.run()

    # the operating point: E', P_m and the internal angles (ANDES's Line adds 1e-8 pu to r and x)
    np.testing.assert_allclose(np.abs(ss.GENCLS._E.v), model.machines.e_internal, atol=1e-5)
    np.testing.assert_allclose(ss.GENCLS.tm0.v, model.machines.p_mech, rtol=1e-5, atol=1e-4)  # the slack: 50 pu on WECC
    d0 = np.asarray(ss.GENCLS.delta0.v)
    np.testing.assert_allclose(d0 - d0[0], model.machines.delta0 - model.machines.delta0[0], atol=1e-5)

    # ANDES's samples onto our grid: a cubic spline per event-free segment (states are continuous)
    ta = np.asarray(ss.dae.ts.t)
    xa = {"delta": np.asarray(ss.dae.ts.x[:, ss.GENCLS.delta.a]),
          "omega": (np.asarray(ss.dae.ts.x[:, ss.GENCLS.omega.a]) - 1.0) * OMEGA_S}  # pu -> rad/s deviation
    t = tr.t
    ours = {"delta": tr.delta, "omega": tr.omega}
    theirs = {k: np.empty_like(v) for k, v in ours.items()}
    edges = (0.0, T_FAULT, T_CLEAR, t[-1])
    for lo, hi in zip(edges[:-1], edges[1:]):
        sa = (ta >= lo - 1e-12) & (ta <= hi + 1e-12)
        tu, first = np.unique(ta[sa], return_index=True)
        g = (t >= lo - 1e-12) & (t <= hi + 1e-12)
        for k in theirs:
            theirs[k][g] = CubicSpline(tu, xa[k][sa][first], axis=0)(t[g])
    rel = {k: v["delta"] - v["delta"][:, :1] for k, v in (("ours", ours), ("theirs", theirs))}
    d_delta = np.abs(rel["ours"] - rel["theirs"]).max(axis=1)
    d_omega = np.abs(ours["omega"] - theirs["omega"]).max(axis=1)
    return t, d_delta, d_omega, float(np.abs(ours["omega"]).max())


def test_classical_model_matches_andes_gencls():
    """Kundur F1 and IEEE 14 F2, open loop: fedgrid's Kron-reduced RK4 classical model against ANDES's
    GENCLS DAE (implicit trapezoid, same 0.01 s step), same H, x'd, D, constant-impedance loads and a
    j1e-4 pu fault at 0.5 s cleared at 0.75 s by the trip of the fault's first circuit. Measured
    (ANDES 2.0.0): max |d(delta_i - delta_1)| <= 1.2e-3 rad, max |d omega| <= 3.8e-3 rad/s over 0..5 s,
    almost all of it ANDES's trapezoid error (halving it with ANDES at 0.001 s); the speed offset
    while faulted (~1e-3 rad/s) is ANDES's first post-event step (1e-4 s) using the pre-event
    derivative. A D off by omega_s or an M off by 2 shows as 0.2 and 2.5 rad/s by 0.75 s."""
    for case_name, fault in (("kundur", "F1"), ("ieee14", "F2")):
        t, d_delta, d_omega, swing = andes_difference(case_name, fault)
        early = t <= 1.5 + 1e-9
        msg = (f"{case_name} {fault}: max|d delta| {d_delta.max():.2e} rad ({d_delta[early].max():.2e} to 1.5 s), "
               f"max|d omega| {d_omega.max():.2e} rad/s ({d_omega[early].max():.2e} to 1.5 s)")
        assert swing > 1.0, msg  # the fault is seen
        assert d_delta[early].max() < 2e-3 and d_omega[early].max() < 6e-3, msg
        assert d_delta.max() < 5e-3 and d_omega.max() < 1.5e-2, msg
        print(msg)


@pytest.mark.parametrize("case_name,fault", [("npcc", "F1"), ("wecc", "F2")])
def test_the_large_cases_match_andes_at_a_finer_step(case_name, fault):
    """NPCC (46 machines, two bus pairs of units merged into one machine each: in ANDES too) F1
    and WECC (29) F2, open loop, over 1 s, ANDES at 0.001 s: at 0.01 s its trapezoid alone
    differs from the 0.001 s solution by more than ours does (ours against ANDES at 0.01 s:
    0.11 and 0.03 rad/s over 3 s). The largest difference falls at the fault's application on
    both (ANDES's first post-event step, at 0.5 s), hence the short horizon. Measured (ANDES 2.0.0):
    NPCC 3.7e-4 rad, 5.6e-3 rad/s (swing 6.4 rad/s); WECC 1.7e-4 rad, 1.6e-3 rad/s (4.5)."""
    t, d_delta, d_omega, swing = andes_difference(case_name, fault, horizon=1.0, andes_dt=0.001)
    msg = f"{case_name} {fault}: max|d delta| {d_delta.max():.2e} rad, max|d omega| {d_omega.max():.2e} rad/s"
    assert swing > 1.0, msg
    assert d_delta.max() < 1e-3 and d_omega.max() < 1e-2, msg
    print(msg)
