"""Who may do what on the bus: the access control generated from the topic table, sender
identity (``wrong_src``), the plant's liveliness binding and the secret files."""

import logging
import os
import re

import pytest

from fedgrid.plant.roles.plant import PlantRole
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.access import (
    AccessError,
    Secrets,
    access_control,
    grants,
    load_credential,
    read_credential_fd,
    read_private,
    write_private,
)
from fedgrid.testbed.contracts.protocol import Out, Role, kinds_for_topic, sender_ok
from fedgrid.testbed.contracts.scenario import grid_model, parse_scenario
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.shells.inprocess import InProcessShell, StalledError
from fedgrid.testbed.shells.node import ZenohShell
from fedgrid.testbed.shells.phase_roles import build_role, phase_roles

AGENTS = tuple(f"G{i}" for i in range(2, 11))
SECRETS = Secrets.new("run1", AGENTS, "G1")
G = grants(SECRETS)


def allowed(user: str, message: str, flow: str, topic: str) -> bool:
    """Whether a Zenoh key ``tb/run1/<topic>`` is inside one of the user's granted key expressions."""
    return any(_includes(k, f"tb/run1/{topic}") for k in G[user].get((message, flow), ()))


def _includes(pattern: str, key: str) -> bool:
    rx = "^" + "/".join(".+" if c == "**" else "[^/]+" if c == "*" else re.escape(c) for c in pattern.split("/")) + "$"
    return re.match(rx, key) is not None


def puts(user, topic):
    return allowed(user, "put", "ingress", topic)


def reads(user, topic):
    return allowed(user, "declare_subscriber", "ingress", topic) and allowed(user, "put", "egress", topic)


def test_each_role_may_put_only_what_it_sends():
    assert all(puts("plant", t) for t in ("pmu/G2", "pmu/G10", "pdc", "grid", "ctl/sync", "ctl/end", "events/plant",
                                          "telemetry/plant"))
    assert not any(puts("plant", t) for t in ("act/G2", "cmd/G2", "fl/global", "telemetry/center"))
    assert all(puts("center", f"cmd/{g}") for g in ("G1", *AGENTS)) and not puts("center", "act/G2")
    assert all(puts("agent/G5", t) for t in ("act/G5", "ctl/ready/agent/G5", "fl/update/G5", "telemetry/agent/G5"))
    assert not any(puts("agent/G5", t) for t in ("act/G6", "cmd/G6", "fl/global", "ctl/end", "ctl/sync",
                                                 "fl/update/G3", "ctl/ready/agent/G6", "telemetry/agent/G6",
                                                 "pmu/G5", "events/plant", "events/agent/G5"))
    assert puts("aggregator", "fl/global") and puts("aggregator", "events/aggregator")
    assert not puts("aggregator", "fl/update/G2") and not puts("aggregator", "events/plant")
    assert allowed("aggregator", "declare_queryable", "ingress", "fl/model")
    assert not allowed("agent/G2", "declare_queryable", "ingress", "fl/model")
    assert G["monitor"].get(("put", "ingress")) is None  # the read-only credential publishes nothing
    assert G["monitor"].get(("liveliness_token", "ingress")) is None


def test_each_role_may_read_only_what_it_reads():
    assert all(reads("agent/G5", t) for t in ("pmu/G5", "cmd/G5", "fl/global", "ctl/sync", "ctl/end"))
    assert not any(reads("agent/G5", t) for t in ("pmu/G6", "cmd/G6", "fl/update/G3", "fl/update/G5", "act/G5",
                                                  "telemetry/plant", "pdc"))
    assert allowed("agent/G5", "query", "ingress", "fl/model") and allowed("agent/G5", "query", "ingress", "grid")
    assert reads("plant", "act/*") and reads("plant", "ctl/ready/**") and reads("plant", "cmd/G1")
    assert not reads("plant", "cmd/G2")
    assert reads("aggregator", "fl/update/*") and not reads("aggregator", "pmu/G2")
    assert reads("monitor", "telemetry/**") and all(reads("monitor", f"events/{w}") for w in ("plant", "aggregator"))
    assert not reads("monitor", "pmu/G2")
    assert not reads("monitor", "pdc") and reads("orchestrator", "pdc")


def test_liveliness_tokens_are_each_role_s_own():
    token = lambda user, topic: allowed(user, "liveliness_token", "ingress", topic)  # noqa: E731
    assert token("agent/G5", "alive/agent/G5") and not token("agent/G5", "alive/agent/G7")
    assert not token("monitor", "alive/monitor") and not token("agent/G5", "alive/plant")
    assert allowed("monitor", "declare_liveliness_subscriber", "ingress", "alive/**")


def test_the_access_control_is_deny_by_default_with_one_subject_per_user():
    acl = access_control(SECRETS)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert sorted(s["usernames"][0] for s in acl["subjects"]) == sorted(SECRETS.passwords)
    assert all(r["permission"] == "allow" for r in acl["rules"])
    ids = [r["id"] for r in acl["rules"]]
    assert len(ids) == len(set(ids))
    assert all(k.startswith("tb/run1/") for r in acl["rules"] for k in r["key_exprs"])


def _spy_run(scenario, phase):
    """Every (role, topic, kind) a phase's roles publish or subscribe to, in one process."""
    seen = set()
    model = grid_model(scenario)
    roles = [build_role(n, scenario, model, phase=phase) for n in phase_roles(phase, scenario)]

    class Spy(InProcessShell):
        def send(self, role, outs):
            for o in outs:
                seen.add((role.name, o.topic, o.kind))
            super().send(role, outs)

    Spy(roles, gens=scenario.generators).run(roles[0])
    return roles, seen


@pytest.mark.parametrize("mode", ["cpfl", "dpfl"])
def test_every_message_a_run_sends_and_every_subscription_is_allowed(mode):
    """The generated access control is complete: a run's own traffic is all allowed (so the
    ACL cannot drift from the roles)."""
    sc = parse_scenario({"name": "acl", "plant": {"horizon": 2.0}, "grid": {"fault": "F2"},
                         "deployment": {"default": mode}})
    roles, seen = _spy_run(sc, "execute")
    assert {k for _, _, k in seen} >= {"pmu", "pdc", "sync", "ready", "end"}
    for user, topic, kind in seen:
        if kind == "get":
            assert allowed(user, "query", "ingress", topic), (user, topic)
        else:
            assert puts(user, topic), (user, topic, kind)
            assert sender_ok(topic, user) and kind in kinds_for_topic(topic), (user, topic, kind)
    for role in roles:
        for pattern in role.subscriptions:
            assert reads(role.name, pattern), (role.name, pattern)
        if role.queryable:
            assert allowed(role.name, "declare_queryable", "ingress", role.queryable)


def test_sender_identity_follows_the_table():
    assert sender_ok("act/G6", "agent/G6") and not sender_ok("act/G6", "agent/G5")
    assert sender_ok("cmd/G6", "center") and not sender_ok("cmd/G6", "agent/G6")
    assert sender_ok("ctl/ready/agent/G2", "agent/G2") and not sender_ok("ctl/ready/agent/G2", "agent/G3")
    assert sender_ok("telemetry/agent/G2", "agent/G2") and not sender_ok("telemetry/agent/G2", "plant")
    assert sender_ok("fl/global", "aggregator") and not sender_ok("fl/global", "center")
    assert not sender_ok("unknown/topic", "plant")


class _Recorder(Role):
    name = "plant"

    def __init__(self):
        super().__init__()
        self.got = []

    def handle(self, topic, msg, now):
        self.got.append((topic, msg.src))
        return []


def test_the_zenoh_shell_rejects_a_message_whose_sender_does_not_own_its_topic():
    role = _Recorder()
    shell = ZenohShell(role, "run1", "tcp/127.0.0.1:1", logging.getLogger("test"), ("G1", *AGENTS))
    shell.send = lambda outs: None
    forged = wire.encode("act", "agent/G5", 1, 3, 0.03, {"gen": "G6", "p_u": 4.0, "source": "dpfl"})
    shell._deliver("tb/run1/act/G6", forged, 0.0)
    assert shell.delivery.rejects["wrong_src"] == 1 and role.got == []
    real = wire.encode("act", "agent/G6", 2, 3, 0.03, {"gen": "G6", "p_u": 0.5, "source": "dpfl"})
    shell._deliver("tb/run1/act/G6", real, 0.0)
    assert role.got == [("act/G6", "agent/G6")]


class _Forger(Role):
    """Agent G5 acting for itself and for G6."""

    name = "agent/G5"

    def start(self, now):
        return [Out(f"act/{g}", "act", {"gen": g, "p_u": 0.5, "source": "dpfl"}, step=0) for g in ("G5", "G6")]


def test_the_in_process_shell_binds_the_sender_by_the_same_rule():
    role = _Recorder()
    role.subscriptions = ("act/*",)
    shell = InProcessShell([role, _Forger()])
    with pytest.raises(StalledError):  # nothing more to do once both actions are delivered
        shell.run(role)
    assert role.got == [("act/G5", "agent/G5")] and shell.deliveries[0].rejects["wrong_src"] == 1


def _ready(plant, name, now=0.0):
    return plant.on_message(f"ctl/ready/{name}", Message("ready", name, 1, None, None, {"role": name}), now)


def test_a_liveliness_token_alone_never_makes_the_plant_count_a_peer(model):
    sc = parse_scenario({"name": "live", "grid": {"fault": "F2"}, "deployment": {"default": "dpfl", "G1": "dpfl"}})
    plant = PlantRole(sc, model, peers={"agent/G2", "agent/G7"})
    plant.start(0.0)
    plant.on_peer("agent/G7", True, 0.0)  # a token before its ready (a forged one, say)
    assert "agent/G7" not in plant.alive and plant.state == "syncing"
    _ready(plant, "agent/G2")
    assert plant.state == "syncing"  # still waiting for G7's own ready
    _ready(plant, "agent/G7")
    assert plant.state == "stepping" and plant.alive == {"agent/G2", "agent/G7"}
    plant.on_peer("agent/G7", False, 0.1)
    plant.on_peer("agent/G7", True, 0.2)  # its token is back: not alive until it speaks itself
    assert "agent/G7" not in plant.alive and "agent/G7" in plant.peers.returning
    act = Message("act", "agent/G7", 5, plant.plant.k, None, {"gen": "G7", "p_u": 0.0, "source": "dpfl"})
    plant.on_message("act/G7", act, 0.3)
    assert "agent/G7" in plant.alive and not plant.peers.returning
    assert [e["peer"] for e in plant.events if e["kind"] == "peer_back"] == ["agent/G7"]


def test_secret_files_are_private_and_passwords_never_printed(tmp_path):
    path = write_private(tmp_path / "s.json", SECRETS.to_json())
    assert path.stat().st_mode & 0o777 == 0o600
    os.chmod(path, 0o644)
    with pytest.raises(AccessError, match="readable by others"):
        read_private(path)
    cred = SECRETS.credential("agent/G5")
    assert cred.password not in repr(cred) and cred.password not in repr(SECRETS)
    with pytest.raises(AccessError, match="no credential"):
        SECRETS.credential("agent/G11")
    bad = write_private(tmp_path / "bad.json", "{\"user\": 1}")
    with pytest.raises(AccessError, match="not a credential"):
        load_credential(bad)
    r, w = os.pipe()
    os.write(w, cred.to_json().encode())
    os.close(w)
    assert read_credential_fd(r) == cred


def test_out_of_table_topics_carry_nothing():
    assert kinds_for_topic("ctl/ready") == frozenset()  # the old shared key: nobody owns it any more
