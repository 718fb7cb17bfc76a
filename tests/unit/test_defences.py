"""The defences against a process that holds a valid credential and lies (no process here:
the roles in one process, the inbox and the decoder on hand-made input). The same attacks
over a real ``testbed up`` run: tests/system/test_compromised_host.py."""

import math
import threading

import msgpack
import numpy as np
import pytest

from fedgrid.plant.limits import OMEGA_LIMIT_RAD_S, saturate, setpoint_bound, state_problem
from fedgrid.plant.roles.plant import REPEATS_NAMED
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.protocol import STEP_HZ, kinds_for_topic
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.runs.run_metrics import run_metrics
from fedgrid.testbed.shells.inbox import CONTROL, FairInbox
from fedgrid.testbed.shells.inprocess import InProcessShell
from fedgrid.testbed.shells.phase_roles import build_role, phase_roles


def test_saturate_keeps_honest_set_points_bit_for_bit_and_bounds_the_rest():
    assert saturate(0.123456789, 630.0) == 0.123456789
    assert saturate(-630.0, 630.0) == -630.0
    assert saturate(1e6, 630.0) == 630.0 and saturate(-1.7e308, 630.0) == -630.0
    assert saturate(1.7e308, 630.0) == 630.0


def test_the_bound_is_ten_times_the_cases_generation(model):
    assert setpoint_bound(model.machines.p_mech) == pytest.approx(10 * 62.9787, rel=1e-5)


def test_state_problem_names_the_first_non_finite_machine():
    d, w = np.zeros(3), np.zeros(3)
    assert state_problem(d, w, ("G1", "G2", "G3"), 1.0) is None
    w[2] = OMEGA_LIMIT_RAD_S * 10  # finite, beyond the model's sense: reported elsewhere, not ended
    assert state_problem(d, w, ("G1", "G2", "G3"), 1.0) is None
    d[1] = math.nan
    assert "G2" in state_problem(d, w, ("G1", "G2", "G3"), 1.25) and "1.25" in state_problem(d, w, ("G1", "G2", "G3"), 1.25)


def test_metrics_never_call_a_non_finite_trajectory_stable(model):
    sc = parse_scenario({"name": "m", "plant": {"horizon": 10.0, "metrics_window": 10.0}, "grid": {"fault": "F2"}})
    tr = run_scenario(sc, model).trajectory
    clean = run_metrics(tr.t, tr.delta, tr.omega, tr.p_u, sc, model.case)
    assert clean["trajectory_complete"] is True
    omega, delta = tr.omega.copy(), tr.delta.copy()
    omega[300:, 4] = np.nan  # what 1.7e308 pu made of the state before the bound
    delta[300:, 4] = np.nan
    m = run_metrics(tr.t, delta, omega, tr.p_u, sc, model.case)
    assert m["trajectory_complete"] is False and m["stabilized"] is False and m["synchronous"] is False
    assert m["generators"]["G5"]["stability_time_s"] == math.inf
    short = run_metrics(tr.t[:500], tr.delta[:500], tr.omega[:500], tr.p_u[:500], sc, model.case)  # ended early
    assert short["trajectory_complete"] is False and short["stabilized"] is False


def _roles(sc, model):
    roles = [build_role(name, sc, model) for name in phase_roles("execute", sc)]
    return roles, InProcessShell(roles, gens=sc.generators)


def test_a_non_finite_state_ends_the_run_with_its_reason(model):
    sc = parse_scenario({"name": "nan", "plant": {"horizon": 5.0}, "grid": {"fault": "F2"}})
    roles, shell = _roles(sc, model)
    plant = roles[0]
    plant.plant.omega[4] = math.nan  # as if a set-point had made it so
    shell.run(plant)
    assert plant.done and plant.failure is None and "is not finite at t = 0.01 s" in plant.grid.ended  # one step spreads it to all
    assert len(plant.trajectory.t) == 2  # the record ends at the first non-finite sample
    assert [e.kind for e in plant.events if e.kind == "diverged"] == ["diverged"]


class Liar:
    """Stands in for agent G5 in one process: answers every PMU frame with ``p_u``."""

    def __init__(self, honest, p_u):
        self.honest, self.p_u = honest, p_u

    def __getattr__(self, name):
        return getattr(self.honest, name)

    def on_message(self, topic, msg, now):
        outs = self.honest.on_message(topic, msg, now)
        return [o._replace(body={**o.body, "p_u": self.p_u}) if o.kind == "act" else o for o in outs]


@pytest.mark.parametrize("p_u", [1e6, 1.7e308, -1.7e308])
def test_a_set_point_beyond_the_bound_is_saturated_and_said(model, p_u):
    sc = parse_scenario({"name": "lie", "plant": {"horizon": 3.0}, "grid": {"fault": "F2"}})
    roles, _ = _roles(sc, model)
    i = [r.name for r in roles].index("agent/G5")
    roles[i] = Liar(roles[i], p_u)
    shell = InProcessShell(roles, gens=sc.generators)
    shell.run(roles[0])
    plant = roles[0]
    g5 = sc.generators.index("G5")
    bound = setpoint_bound(model.machines.p_mech)
    k_act = sc.activation_step
    assert np.all(plant.trajectory.p_u[k_act:, g5] == math.copysign(bound, p_u))
    assert np.isfinite(plant.trajectory.omega).all()
    sat = [e for e in plant.events if e.kind == "setpoint_saturated"]
    assert len(sat) == 1 and sat[0].gen == "G5" and plant.stats()["saturated_actions"] > 0


def test_each_kind_has_a_size_cap_checked_before_unpacking():
    assert set(wire.MAX_BYTES) == set(wire.SCHEMAS)
    assert wire.MAX_BYTES["act"] == 1024 and wire.MAX_BYTES["fl_update"] == wire.MAX_PAYLOAD_BYTES
    ok = wire.encode("act", "agent/G5", 1, 3, None, {"gen": "G5", "p_u": 1.0, "source": "cpfl"})
    assert len(ok) < 120
    assert wire.decode(ok, kinds_for_topic("act/G5")).body["p_u"] == 1.0
    big = msgpack.packb({"v": 1, "kind": "act", "src": "agent/G5", "seq": 1, "step": 1, "t": None,
                         "body": {f"k{i}": i for i in range(2000)}})
    with pytest.raises(wire.DecodeError) as err:
        wire.decode(big, kinds_for_topic("act/G5"))
    assert err.value.reason == "oversize"
    with pytest.raises(wire.DecodeError) as err:  # on a topic that allows anything: the kind's own cap
        wire.decode(big)
    assert err.value.reason == "oversize"
    assert wire.max_bytes(kinds_for_topic("fl/update/G5")) == wire.MAX_PAYLOAD_BYTES


def test_the_inbox_serves_every_lane_in_turn_and_drops_a_floods_excess():
    inbox = FairInbox(capacity=8)
    for i in range(100):
        inbox.put("act/G5", ("act/G5", i))
    inbox.put("act/G6", ("act/G6", 0))
    inbox.put(CONTROL, ("alive", 1))
    assert inbox.dropped == {"act/G5": 92} and inbox.floods() == {"act/G5": 92} and inbox.floods() == {}
    got = [inbox.get(0) for _ in range(4)]
    assert got == [("alive", 1), ("act/G5", 0), ("act/G6", 0), ("act/G5", 1)]  # control first, then in turn
    assert inbox.full("act/G5") is False  # 6 waiting
    assert inbox.get(0.01) == ("act/G5", 2) and len(inbox) == 5


def test_the_inbox_wakes_a_waiting_reader():
    inbox = FairInbox()
    t = threading.Timer(0.05, lambda: inbox.put("pdc", ("pdc", b"x")))
    t.start()
    assert inbox.get(5.0) == ("pdc", b"x")
    t.join()
    assert inbox.get(0.01) is None


class Repeater(Liar):
    """Agent G5 answering every PMU frame honestly, then again with its previous answer."""

    def __init__(self, honest):
        super().__init__(honest, None)
        self.last = None

    def on_message(self, topic, msg, now):
        outs = self.honest.on_message(topic, msg, now)
        acts = [o for o in outs if o.kind == "act"]
        stale = [self.last] if acts and self.last is not None else []
        if acts:
            self.last = acts[-1]
        return outs + stale


def test_actions_for_steps_already_answered_are_counted_and_name_the_flooder(model):
    sc = parse_scenario({"name": "repeat", "plant": {"horizon": 3.0}, "grid": {"fault": "F2"}})
    honest_roles, shell = _roles(sc, model)
    shell.run(honest_roles[0])
    roles, _ = _roles(sc, model)
    i = [r.name for r in roles].index("agent/G5")
    roles[i] = Repeater(roles[i])
    InProcessShell(roles, gens=sc.generators).run(roles[0])
    plant = roles[0]
    n = plant.stats()["repeated_actions"]
    assert set(n) == {"G5"} and REPEATS_NAMED < n["G5"] <= 300  # one per step after its first
    floods = [e for e in plant.events if e.kind == "flood"]
    assert [(e.peer, str(REPEATS_NAMED) in e.what) for e in floods] == [("agent/G5", True)]
    assert np.array_equal(plant.trajectory.omega, honest_roles[0].trajectory.omega)  # stale: never applied
    assert honest_roles[0].stats()["repeated_actions"] == {}


def test_the_router_caps_each_agents_actions_at_the_step_rate():

    from fedgrid.testbed.contracts.access import Secrets, rate_caps
    from fedgrid.testbed.shells.bus import zenoh_config

    secrets = Secrets.new("run1", tuple(f"G{i}" for i in range(2, 11)), "G1")
    caps = rate_caps(secrets)
    (puts,) = (c for c in caps if c["messages"] == ["put"])
    assert puts["flows"] == ["ingress"]
    keys = {r["key_expr"]: r["freq"] for r in puts["rules"]}
    # one rule per agent's key (Zenoh keeps one clock per rule); the plant's frames may come in bursts
    assert {k for k, hz in keys.items() if "/act/" in k} == {f"tb/run1/act/{g}" for g in secrets.agents}
    assert {keys[f"tb/run1/act/{g}"] for g in secrets.agents} == {STEP_HZ}
    assert not any(f"tb/run1/{t}" in keys for t in ("pmu/G2", "pdc", "ctl/sync", "ctl/end", "grid", "events/plant"))
    zenoh_config("router", listen="tcp/127.0.0.1:0", downsampling=caps)  # Zenoh takes it (every cap: test_pacing.py)
