"""The classical model against an independent simulator: ANDES 2 (CURENT, GPL-3.0-or-later; a
test-only dependency of the `test` extra) with its GENCLS machines, on Kundur and IEEE 14."""

from importlib import resources

import andes
import numpy as np
from scipy.interpolate import CubicSpline

from fedgrid.plant.dynamics import OMEGA_S
from fedgrid.plant.network import load_case
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.scenario import grid_model, parse_scenario


def test_classical_model_matches_andes_gencls():
    """Kundur F1 and IEEE 14 F2, open loop: fedgrid's Kron-reduced RK4 classical model against ANDES's
    GENCLS DAE (implicit trapezoid, same 0.01 s step), same H, x'd, D, constant-impedance loads and a
    j1e-4 pu fault at 0.5 s cleared at 0.75 s by the trip of the fault's first circuit. Measured
    (ANDES 2.0.0): max |d(delta_i - delta_1)| <= 1.2e-3 rad, max |d omega| <= 3.8e-3 rad/s over 0..5 s,
    almost all of it ANDES's trapezoid error (halving it with ANDES at 0.001 s); the speed offset
    while faulted (~1e-3 rad/s) is ANDES's first post-event step (1e-4 s) using the pre-event
    derivative. A D off by omega_s or an M off by 2 shows as 0.2 and 2.5 rad/s by 0.75 s."""

    t_fault, t_clear, xf, damping = 0.5, 0.75, 1e-4, 0.1
    for case_name, fault in (("kundur", "F1"), ("ieee14", "F2")):
        case = load_case(case_name)
        # ours: open loop at every machine (the reference machine keeps CPFL unless named)
        sc = parse_scenario({
            "name": "andes_check", "grid": {"case": case_name, "fault": {"name": fault}},
            "plant": {"horizon": 5.0, "dt": 0.01, "damping": damping, "fault_impedance": [0.0, xf]},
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
        static = {int(b): g for mdl in (ss.PV, ss.Slack) for b, g in zip(mdl.bus.v, mdl.idx.v)}
        bus_vn = dict(zip((int(b) for b in ss.Bus.idx.v), ss.Bus.Vn.v))
        for i, name in enumerate(case.gen_names):
            bus = int(case.bus_ids[case.gen_bus[i]])
            ss.add("GENCLS", {"idx": name, "bus": bus, "gen": static[bus], "Sn": case.base_mva, "Vn": bus_vn[bus],
                              "fn": 60.0, "M": 2.0 * case.inertia_s[i],  # ANDES's M = 2H (s)
                              "D": damping * OMEGA_S,  # pu power per pu speed = ours (per rad/s) * omega_s
                              "ra": 0.0, "xd1": case.xd_prime[i]})
        ss.add("Fault", {"idx": "F", "bus": bus_fault, "tf": t_fault, "tc": t_clear, "xf": xf, "rf": 0.0})
        fb, tb = (int(case.bus_ids[case.f_bus[k_trip]]), int(case.bus_ids[case.t_bus[k_trip]]))
        line = [idx for idx, b1, b2, r, x in zip(ss.Line.idx.v, ss.Line.bus1.v, ss.Line.bus2.v, ss.Line.r.v, ss.Line.x.v)
                if {int(b1), int(b2)} == {fb, tb} and abs(r - case.r[k_trip]) < 1e-9 and abs(x - case.x[k_trip]) < 1e-9]
        assert len(line) == 1, line
        ss.add("Toggle", {"idx": "T", "model": "Line", "dev": line[0], "t": t_clear})
        ss.setup()
        ss.PQ.config.p2p = ss.PQ.config.p2i = ss.PQ.config.q2q = ss.PQ.config.q2i = 0.0
        ss.PQ.config.p2z = ss.PQ.config.q2z = 1.0  # constant impedance (ANDES's default too)
        ss.PFlow.config.tol = 1e-12
        assert ss.PFlow.run()
        cfg = ss.TDS.config
        cfg.tf, cfg.tstep, cfg.fixt, cfg.shrinkt, cfg.criteria, cfg.no_tqdm, cfg.tol = 5.0, 0.01, 1, 0, 0, 1, 1e-10
        assert ss.TDS.run()

        # the operating point: E', P_m and the internal angles (ANDES's Line adds 1e-8 pu to r and x)
        np.testing.assert_allclose(np.abs(ss.GENCLS._E.v), model.machines.e_internal, atol=1e-5)
        np.testing.assert_allclose(ss.GENCLS.tm0.v, model.machines.p_mech, atol=1e-4)
        d0 = np.asarray(ss.GENCLS.delta0.v)
        np.testing.assert_allclose(d0 - d0[0], model.machines.delta0 - model.machines.delta0[0], atol=1e-5)

        # ANDES's samples onto our grid: a cubic spline per event-free segment (states are continuous)
        ta = np.asarray(ss.dae.ts.t)
        xa = {"delta": np.asarray(ss.dae.ts.x[:, ss.GENCLS.delta.a]),
              "omega": (np.asarray(ss.dae.ts.x[:, ss.GENCLS.omega.a]) - 1.0) * OMEGA_S}  # pu -> rad/s deviation
        t = tr.t
        ours = {"delta": tr.delta, "omega": tr.omega}
        theirs = {k: np.empty_like(v) for k, v in ours.items()}
        edges = (0.0, t_fault, t_clear, t[-1])
        for lo, hi in zip(edges[:-1], edges[1:]):
            sa = (ta >= lo - 1e-12) & (ta <= hi + 1e-12)
            tu, first = np.unique(ta[sa], return_index=True)
            g = (t >= lo - 1e-12) & (t <= hi + 1e-12)
            for k in theirs:
                theirs[k][g] = CubicSpline(tu, xa[k][sa][first], axis=0)(t[g])
        rel = {k: v["delta"] - v["delta"][:, :1] for k, v in (("ours", ours), ("theirs", theirs))}
        d_delta = np.abs(rel["ours"] - rel["theirs"])
        d_omega = np.abs(ours["omega"] - theirs["omega"])
        early = t <= 1.5 + 1e-9
        msg = (f"{case_name} {fault}: max|d delta| {d_delta.max():.2e} rad ({d_delta[early].max():.2e} to 1.5 s), "
               f"max|d omega| {d_omega.max():.2e} rad/s ({d_omega[early].max():.2e} to 1.5 s)")
        assert np.abs(ours["omega"]).max() > 1.0, msg  # the fault is seen
        assert d_delta[early].max() < 2e-3 and d_omega[early].max() < 6e-3, msg
        assert d_delta.max() < 5e-3 and d_omega.max() < 1.5e-2, msg
        print(msg)
