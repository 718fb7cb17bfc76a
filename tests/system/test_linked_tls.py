"""Linked routers and role clients over mutual TLS, every certificate bound to its holder.

``testbed router-config --tls-ca CA --tls-ca-key KEY`` issues the certificates (the hub's
common name ``hub/<run>``, the second router's ``router``, each process's its user name) and
writes access control that requires them: B's subject for the link is the hub's certificate
(and Zenoh id), A's the ``router`` user with its certificate, each role's its user with its
certificate. Real routers (``fedgrid.testbed.shells.router --config``, the router core
``zenohd`` would run) on loopback, real Zenoh clients. The CA comes from ``trustme``."""

import json
import re
import time
from contextlib import ExitStack
from pathlib import Path

import pytest
import zenoh

from fedgrid.testbed.contracts.access import ROUTER_USER, AccessError, hub_common_name
from fedgrid.testbed.shells.bus import Tls, config_dict, free_port, key, open_client
from fedgrid.testbed.tools.router_config import secrets_for, write_router_config
from tests.support import wait_for, write_scenario
from tests.system.test_two_routers import RAW, accepts, router


@pytest.fixture
def ca(tmp_path):
    """A CA (``trustme``) as files: (CA certificate, CA key, the ``trustme.CA``)."""
    import trustme

    authority = trustme.CA()
    authority.cert_pem.write_to_path(str(tmp_path / "ca.pem"))
    authority.private_key_pem.write_to_path(str(tmp_path / "ca.key"))
    (tmp_path / "ca.key").chmod(0o600)
    return tmp_path / "ca.pem", tmp_path / "ca.key", authority


def started_router(stack: ExitStack, conf: Path, port: int, log: Path) -> None:
    router(stack, conf, log)
    wait_for(lambda: accepts("127.0.0.1", port), 10, f"router {log.stem}")


def linked_tls(tmp_path: Path, ca, b_links_to: str | None = None):
    """The run's secrets and both routers' configurations over mutual TLS, issued from ``ca``:
    A at a free port, B at another, linking to A (or to ``b_links_to``)."""
    pa, pb = free_port(), free_port()
    a, b = f"tls/127.0.0.1:{pa}", f"tls/127.0.0.1:{pb}"
    secrets = secrets_for(write_scenario(tmp_path / "linked.yaml", RAW), linked=True)
    conf_a = write_router_config(secrets, tmp_path / "a", a, issue_from=ca[:2])
    conf_b = write_router_config(secrets_for(tmp_path / "a"), tmp_path / "b", b, connect_to=b_links_to or a,
                                 issue_from=ca[:2])
    return secrets, (a, pa, conf_a), (b, pb, conf_b)


def tls_of(tmp_path: Path, side: str) -> Tls:
    """The folder of per-user pairs router-config issued on ``side`` (``a`` or ``b``)."""
    folder = str(tmp_path / side / "tls")
    return Tls(str(tmp_path / "ca.pem"), folder, folder)


def test_linked_routers_over_mutual_tls_carry_the_run_and_hold_their_clients(tmp_path, ca):
    """G2 on B puts ``act/G2``: the plant on A hears it; the plant's ``pmu/G3`` reaches G3 on
    B; G2's put on ``act/G3`` is refused by B. Each router's certificate names it."""
    secrets, (a, pa, conf_a), (b, pb, conf_b) = linked_tls(tmp_path, ca)
    from fedgrid.testbed.shells.certs import common_name

    assert common_name(tmp_path / "a" / "tls" / "hub.pem") == hub_common_name(secrets.run_id)
    assert common_name(tmp_path / "b" / "tls" / "router.pem") == ROUTER_USER
    assert common_name(tmp_path / "a" / "tls" / "agent_G5.pem") == "agent/G5"
    assert (tmp_path / "a" / "tls" / "agent_G5.key").stat().st_mode & 0o777 == 0o600
    run = secrets.run_id
    with ExitStack() as stack:
        started_router(stack, conf_a, pa, tmp_path / "a.log")
        started_router(stack, conf_b, pb, tmp_path / "b.log")
        sessions = {who: open_client(at, secrets.credential(who), tls_of(tmp_path, side))
                    for who, at, side in (("plant", a, "a"), ("agent/G2", b, "b"), ("agent/G3", b, "b"))}
        for s in sessions.values():
            stack.callback(s.close)
        got = []
        sessions["plant"].declare_subscriber(key(run, "act/*"), lambda smp: got.append(str(smp.key_expr)))
        sessions["agent/G3"].declare_subscriber(key(run, "pmu/G3"), lambda smp: got.append(str(smp.key_expr)))
        time.sleep(1.0)  # the declarations cross the link
        for who, topic in (("agent/G2", "act/G2"), ("agent/G2", "act/G3"), ("plant", "pmu/G3")):
            sessions[who].put(key(run, topic), b"x")
        wait_for(lambda: len(got) >= 2, 10, "the link's messages")
        time.sleep(0.5)
        assert sorted(got) == [key(run, "act/G2"), key(run, "pmu/G3")]


@pytest.mark.parametrize("holds", ["router", "agent/G5", "the hub's"])
def test_a_fake_hub_with_the_hubs_id_but_another_certificate_gets_nothing(tmp_path, ca, holds):
    """B links to a router that claims the hub's Zenoh id, accepts B's sign-in (it knows the
    router password) and holds a certificate of the run's CA for the hub's address, but with
    another common name (``router``: B's own, stolen). The TLS link comes up, yet B's access
    control matches no subject for it: G2's puts on B never reach the fake hub's listener,
    the fake hub's ``pmu/G3`` never reaches G3. The same router with a certificate naming the
    hub (the control: what only the hub should hold) gets both through."""
    fake_port = free_port()
    fake = f"tls/127.0.0.1:{fake_port}"
    secrets, _, (b, pb, conf_b) = linked_tls(tmp_path, ca, b_links_to=fake)
    genuine = holds == "the hub's"
    stolen = ca[2].issue_cert("127.0.0.1", common_name=hub_common_name(secrets.run_id) if genuine else holds)
    stolen.cert_chain_pems[0].write_to_path(str(tmp_path / "fake.pem"))
    stolen.private_key_pem.write_to_path(str(tmp_path / "fake.key"))
    fake_tls = Tls(str(ca[0]), str(tmp_path / "fake.pem"), str(tmp_path / "fake.key"))
    # an open router that accepts B's sign-in (as code that skips the check, or a stolen password, would)
    (tmp_path / "fake_users.txt").write_text(secrets.users_dictionary())
    conf = config_dict("router", listen=fake, tls=fake_tls, zid=secrets.hub_zid(),
                       users_file=str(tmp_path / "fake_users.txt"))
    conf["adminspace"] = {"enabled": True, "permissions": {"read": True, "write": False}}  # to see B's link
    (tmp_path / "fake.json5").write_text(json.dumps(conf))
    run = secrets.run_id
    with ExitStack() as stack:
        started_router(stack, tmp_path / "fake.json5", fake_port, tmp_path / "fake.log")
        started_router(stack, conf_b, pb, tmp_path / "b.log")
        spy = zenoh.open(zenoh.Config.from_json5(json.dumps(config_dict(
            "client", connect=fake, tls=fake_tls, credential=secrets.credential("plant")))))
        stack.callback(spy.close)
        g2, g3 = (open_client(b, secrets.credential(who), tls_of(tmp_path, "b")) for who in ("agent/G2", "agent/G3"))
        stack.callback(g2.close)
        stack.callback(g3.close)
        heard, got = [], []
        spy.declare_subscriber(key(run, "act/**"), lambda smp: heard.append(str(smp.key_expr)))
        g3.declare_subscriber(key(run, "pmu/G3"), lambda smp: got.append(str(smp.key_expr)))
        wait_for(lambda: linked_routers(spy), 20, "B's link to the fake hub")  # the TLS link is up
        time.sleep(1.0)
        for _ in range(5):
            g2.put(key(run, "act/G2"), b"x")
            spy.put(key(run, "pmu/G3"), b"forged")
            time.sleep(0.1)
        time.sleep(1.0)
        if genuine:
            assert heard and got
        else:
            assert heard == [] and got == []


def linked_routers(spy) -> set[str]:
    """The Zenoh ids of the routers linked to the spy's router (its admin space)."""
    ids = set()
    for reply in spy.get("@/*/router", timeout=2.0):
        if reply.ok is not None:
            info = json.loads(reply.ok.payload.to_string())
            ids |= {s["peer"] for s in info.get("sessions", []) if s.get("whatami") == "router"}
    return ids


def test_a_role_with_another_roles_certificate_is_refused_with_its_own_accepted(tmp_path, ca):
    """One router over mutual TLS (``router-config --tls-ca --tls-ca-key``): G5's password with
    G5's certificate puts ``act/G5`` and hears ``pmu/G5``; the same password with G6's
    certificate (the router's CA signed it) gets a session, but no subject: nothing it puts
    reaches the plant, nothing reaches it. Our own client refuses the mismatch before it
    connects (one line)."""
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    secrets = secrets_for(write_scenario(tmp_path / "one.yaml", RAW))
    conf = write_router_config(secrets, tmp_path / "p", endpoint, issue_from=ca[:2])
    acl = json.loads(re.sub(r"^//.*\n", "", conf.read_text()))["access_control"]
    assert {"id": "agent_G5", "usernames": ["agent/G5"], "cert_common_names": ["agent/G5"]} in acl["subjects"]
    folder = tmp_path / "p" / "tls"
    own = Tls(str(ca[0]), str(folder), str(folder))
    other = Tls(str(ca[0]), str(folder / "agent_G6.pem"), str(folder / "agent_G6.key"))
    g5 = secrets.credential("agent/G5")
    run = secrets.run_id
    with ExitStack() as stack:
        started_router(stack, conf, port, tmp_path / "router.log")
        with pytest.raises(AccessError, match="common name 'agent/G6', not 'agent/G5'"):
            open_client(endpoint, g5, other)
        plant = open_client(endpoint, secrets.credential("plant"), own)
        stack.callback(plant.close)
        honest = open_client(endpoint, g5, own)
        stack.callback(honest.close)
        # the attacker's own client, which does not check: G5's password, G6's certificate
        rogue = zenoh.open(zenoh.Config.from_json5(json.dumps(
            config_dict("client", connect=endpoint, credential=g5, tls=other))))
        stack.callback(rogue.close)
        at_plant, at_honest, at_rogue = [], [], []
        plant.declare_subscriber(key(run, "act/*"), lambda smp: at_plant.append(smp.payload.to_bytes()))
        honest.declare_subscriber(key(run, "pmu/G5"), lambda smp: at_honest.append(smp.payload.to_bytes()))
        rogue.declare_subscriber(key(run, "pmu/G5"), lambda smp: at_rogue.append(smp.payload.to_bytes()))
        time.sleep(1.0)
        for _ in range(3):
            rogue.put(key(run, "act/G5"), b"rogue")
            honest.put(key(run, "act/G5"), b"honest")
            plant.put(key(run, "pmu/G5"), b"pmu")
            time.sleep(0.2)
        wait_for(lambda: len(at_plant) >= 3 and len(at_honest) >= 3, 10, "the honest G5's messages")
        time.sleep(0.5)
        assert set(at_plant) == {b"honest"} and set(at_honest) == {b"pmu"} and at_rogue == []
