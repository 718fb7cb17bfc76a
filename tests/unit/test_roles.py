"""The roles as state machines, driven by the in-process shell (no I/O)."""

import numpy as np
import pytest

from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.protocol import Role
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.shells.inprocess import InProcessShell, run_in_process
from fedgrid.testbed.shells.phase_roles import build_role, role_names
from tests.support import shipped


@pytest.mark.parametrize("name", ["f2_cpfl", "f2_dpfl", "f1_open_loop"])
def test_roles_reproduce_the_reference_loop_exactly(name, model):
    """The first 30 s of each (the fault, its clearing and the swing; the 300 s run is
    `testbed bench plant`'s, and up == run over whole runs is tests/system/test_multiprocess.py's)."""
    raw = shipped(name)
    raw["plant"] = {**raw.get("plant", {}), "horizon": 30.0, "metrics_window": 30.0}
    sc = parse_scenario(raw)
    plant = run_in_process(sc, model)
    ref = run_scenario(sc, model).trajectory
    for key in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(getattr(plant.trajectory, key), getattr(ref, key)), key


def test_the_wire_round_trip_changes_nothing(model):
    sc = parse_scenario({"name": "w", "plant": {"horizon": 5.0}, "grid": {"fault": "F2"}})
    a = run_in_process(sc, model).trajectory
    b = run_in_process(sc, model, wire=True).trajectory
    assert np.array_equal(a.delta, b.delta) and np.array_equal(a.p_u, b.p_u)


class Silent(Role):
    """A role that never answers anything (a hung agent)."""

    def __init__(self, name):
        super().__init__()
        self.name = name
        self.subscriptions = ("ctl/sync",)


def test_a_hung_agent_costs_one_deadline_then_zero_setpoint(model):
    sc = parse_scenario({"name": "hung", "plant": {"horizon": 2.0}, "grid": {"fault": "F2"},
                         "runtime": {"step_deadline_s": 1.5}})
    roles = [build_role(n, sc, model) for n in role_names(sc) if n != "agent/G7"]
    hung = Silent("agent/G7")
    roles.append(hung)
    shell = InProcessShell(roles)
    shell.run(roles[0])
    plant = roles[0]
    # Silent answers sync with ready (base Role), then never acts: one timeout, then not waited for
    assert shell.now == pytest.approx(1.5)
    timeouts = [e for e in plant.events if e["kind"] == "action_timeout"]
    assert len(timeouts) == 1 and timeouts[0]["gen"] == "G7"
    g7 = 6
    assert np.all(plant.trajectory.p_u[:, g7] == 0.0) and np.all(plant.trajectory.source[:, g7] == 4)
    assert plant.state == "done"


class SlowStart(Role):
    """An agent (any role, wrapped) that ignores the first ``n`` messages after ready: a hung host."""

    def __init__(self, inner, n):
        super().__init__()
        self.inner, self.n = inner, n
        self.name, self.subscriptions = inner.name, inner.subscriptions

    def on_message(self, topic, msg, now):
        if msg.kind not in ("sync", "end") and self.n > 0:
            self.n -= 1
            return []
        return self.inner.on_message(topic, msg, now)


def test_when_every_peer_hangs_at_once_the_plant_steps_on_and_takes_them_back(model):
    sc = parse_scenario({"name": "allhung", "plant": {"horizon": 2.0}, "grid": {"fault": "F2"},
                         "deployment": {"default": "dpfl"}, "runtime": {"step_deadline_s": 1.0}})
    roles = [build_role(n, sc, model) for n in role_names(sc)]
    roles = roles[:1] + [SlowStart(r, 3) if r.name.startswith("agent/") or r.name == "center" else r for r in roles[1:]]
    shell = InProcessShell(roles)
    shell.run(roles[0])
    plant = roles[0]
    assert [e["gen"] for e in plant.events if e["kind"] == "action_timeout"] == ["G1", *(f"G{i}" for i in range(2, 11))]
    assert sorted(e["gen"] for e in plant.events if e["kind"] == "peer_back") == sorted(f"G{i}" for i in range(1, 11))
    src = plant.trajectory.source
    assert np.all(src[100:, 1:] == 1) and np.all(src[100:, 0] == 2)  # everyone controls again


def test_a_dead_center_makes_cpfl_agents_fall_back_to_dpfl(model):
    sc = parse_scenario({"name": "nocenter", "plant": {"horizon": 3.0}, "grid": {"fault": "F2"}})
    roles = [build_role(n, sc, model) for n in role_names(sc)]
    shell = InProcessShell(roles)
    center = roles[1]
    assert center.name == "center"
    # the center stops answering at step 100 and its liveliness goes away
    original = center.on_message

    def dying(topic, msg, now):
        if msg.step is not None and msg.step >= 100:
            center.done = True
            out = []
            for r in roles:
                if r is not center:
                    out_r = r.on_peer("center", False, now)
                    shell.send(r, out_r)
            center.on_message = lambda *a: []
            return out
        return original(topic, msg, now)

    center.on_message = dying
    shell._subscribers.clear()
    shell.run(roles[0])
    tr = roles[0].trajectory
    assert np.all(tr.source[101:, 1:] == 1)  # dpfl at G2..G10
    assert np.all(tr.source[101:, 0] == 1)  # G1's fallback
    assert np.all(tr.source[76:100, :] == 2)  # cpfl while the center lived
    assert any(e["kind"] == "peer_lost" and e["peer"] == "center" for e in roles[0].events)


def test_the_plant_runs_on_alone_when_every_agent_is_gone(model):
    """Nobody to wait for: the remaining 30000 steps run in a loop (no recursion limit)."""
    from fedgrid.plant.roles.plant import PlantRole
    from fedgrid.testbed.contracts.wire import Message

    sc = parse_scenario({"name": "alone", "grid": {"fault": "F2"}, "deployment": {"default": "dpfl", "G1": "dpfl"}})
    plant = PlantRole(sc, model, peers={"agent/G2"})
    plant.start(0.0)
    plant.on_message("ctl/ready/agent/G2", Message("ready", "agent/G2", 1, None, None, {"role": "agent/G2"}), 0.0)
    out = plant.on_peer("agent/G2", False, 0.1)
    assert plant.done and plant.plant.k == sc.plant.n_steps and out[-1].kind == "end"


def _restarted_cpfl_agent(center_token_seen: bool):
    """Agent G5 (CPFL, the learned model its fallback) started mid-run at step 500, as the
    supervisor restarts it: no delta* until the plant answers its query, and the center's
    liveliness token seen at its start or not (a center already gone is never seen to go)."""
    import numpy as np

    from fedgrid.agents.roles.agent import AgentRole
    from fedgrid.testbed.contracts.names import CENTER

    sc = parse_scenario({"name": "r", "plant": {"horizon": 10.0}, "grid": {"fault": "F2"},
                         "deployment": {"default": "cpfl"}, "runtime": {"fallback": "dpfl"}})
    role = AgentRole("G5", sc)
    if center_token_seen:
        role.on_peer(CENTER, True, 0.0)

    def pmu(k):
        return Message("pmu", "plant", k, k, k * 0.01, {"gen": "G5", "delta": 0.3, "omega": 0.01, "topo": 1})

    first = role.on_message("pmu/G5", pmu(500), 0.0)
    assert [(o.topic, o.kind) for o in first][1] == ("grid", "get")  # ESS at 0 while it asks for delta*
    role.on_message("grid", Message("grid", "plant", 1, 500, 5.0, {
        "version": 1, "tripped": np.zeros((0, 2), np.int64), "faults": np.zeros((0, 3)),
        "delta_star": np.full(10, 0.25)}), 0.0)
    return role, role.on_message("pmu/G5", pmu(501), 0.0)


def test_a_restarted_agent_does_not_wait_for_a_center_it_never_saw():
    role, out = _restarted_cpfl_agent(center_token_seen=False)
    assert [o.kind for o in out] == ["act"] and out[0].body["source"] == "dpfl"  # its fallback, at once
    role, out = _restarted_cpfl_agent(center_token_seen=True)
    assert out == [] and role.commands.waiting  # a live center: its command is waited for
