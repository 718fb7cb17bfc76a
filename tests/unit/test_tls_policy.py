"""The TLS parts of the bus policy, without processes: the access control's subjects bound to
certificates, ``router-config``'s issuing (each certificate names its user) and its
refusals (linked routers over plain TCP, half a TLS setup, a router certificate of the wrong
name), and a client's own check of its certificate before it connects."""

import json
import re

import pytest

from fedgrid.testbed.contracts.access import (
    HUB,
    ROUTER_LINK,
    ROUTER_USER,
    AccessError,
    Secrets,
    access_control,
    hub_common_name,
)
from fedgrid.testbed.shells.bus import Tls
from fedgrid.testbed.shells.certs import cert_stem, check_cert, common_name, issue, load_ca
from fedgrid.testbed.tools.cli import main
from fedgrid.testbed.tools.router_config import secrets_for, write_router_config
from tests.support import write_scenario

RAW = {"name": "tlsunit", "plant": {"horizon": 1.0}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}}


@pytest.fixture
def ca(tmp_path):
    import trustme

    authority = trustme.CA()
    authority.cert_pem.write_to_path(str(tmp_path / "ca.pem"))
    authority.private_key_pem.write_to_path(str(tmp_path / "ca.key"))
    return tmp_path / "ca.pem", tmp_path / "ca.key"


def conf_of(path):
    return json.loads(re.sub(r"^//.*\n", "", path.read_text()))


def subject(acl: dict, sid: str) -> dict:
    return next(s for s in acl["subjects"] if s["id"] == sid)


def test_without_tls_subjects_are_user_names_and_the_hub_its_zenoh_id():
    s = Secrets.new("r1", ("G2", "G3"), "G1", linked=True)
    acl = access_control(s)
    assert subject(acl, "agent_G2") == {"id": "agent_G2", "usernames": ["agent/G2"]}
    assert subject(acl, HUB) == {"id": HUB, "zids": [s.hub_zid()]}


def test_with_tls_every_user_needs_its_certificate_and_the_hub_its_own():
    s = Secrets.new("r1", ("G2", "G3"), "G1", linked=True, hosts=("b",))
    acl = access_control(s, certs=True, hub_tls=True)
    for user in s.passwords:
        sid = user.replace("/", "_")
        assert subject(acl, sid) == {"id": sid, "usernames": [user], "cert_common_names": [user]}
    assert subject(acl, HUB) == {"id": HUB, "zids": [s.hub_zid()], "cert_common_names": [hub_common_name("r1")]}
    link = next(p for p in acl["policies"] if p["id"] == ROUTER_LINK)
    assert link["subjects"] == [ROUTER_USER, HUB]  # router: the user and, with TLS, its certificate
    assert hub_common_name("r1") not in s.passwords  # no user can hold the hub's name


def test_issued_certificates_name_their_user_and_verify_against_the_ca(tmp_path, ca):
    pair = load_ca(*ca)
    pem, key = issue(pair, "agent/G5", tmp_path / "tls", cert_stem("agent/G5"))
    assert pem.name == "agent_G5.pem" and key.stat().st_mode & 0o777 == 0o600
    assert common_name(pem) == "agent/G5"  # a UTF8String holds the slash
    check_cert(pem, "agent/G5", ca[0])
    with pytest.raises(AccessError, match="common name 'agent/G5', not 'agent/G6'"):
        check_cert(pem, "agent/G6")
    with pytest.raises(AccessError, match="1 to 64 characters"):
        issue(pair, "x" * 65, tmp_path / "tls", "long")
    with pytest.raises(AccessError, match="is not the key of the CA"):
        load_ca(ca[0], key)


def test_a_certificate_of_another_ca_is_refused_by_the_check(tmp_path, ca):
    import trustme

    other = trustme.CA()
    cert = other.issue_cert("x", common_name="agent/G5")
    cert.cert_chain_pems[0].write_to_path(str(tmp_path / "o.pem"))
    with pytest.raises(AccessError, match="not issued by the CA"):
        check_cert(tmp_path / "o.pem", "agent/G5", ca[0])


def test_a_client_picks_its_own_pair_from_a_folder_and_refuses_another_users(tmp_path, ca):
    pair = load_ca(*ca)
    for user in ("agent/G5", "agent/G6"):
        issue(pair, user, tmp_path / "tls", cert_stem(user))
    folder = str(tmp_path / "tls")
    assert Tls(str(ca[0]), folder, folder).for_user("agent/G5").cert == str(tmp_path / "tls" / "agent_G5.pem")
    with pytest.raises(AccessError, match="not found"):
        Tls(str(ca[0]), folder, folder).for_user("agent/G7")
    g6 = Tls(str(ca[0]), str(tmp_path / "tls" / "agent_G6.pem"), str(tmp_path / "tls" / "agent_G6.key"))
    with pytest.raises(AccessError, match="common name 'agent/G6', not 'agent/G5'"):
        g6.for_user("agent/G5")


def test_router_config_issues_every_certificate_for_linked_routers(tmp_path, ca):
    secrets = secrets_for(write_scenario(tmp_path / "s.yaml", RAW), linked=True, hosts=("b",))
    conf_a = conf_of(write_router_config(secrets, tmp_path / "a", "tls/127.0.0.1:17447", issue_from=ca))
    conf_b = conf_of(write_router_config(secrets, tmp_path / "b", "tls/127.0.0.1:17448",
                                         connect_to="tls/127.0.0.1:17447", issue_from=ca))
    hub_tls, b_tls = conf_a["transport"]["link"]["tls"], conf_b["transport"]["link"]["tls"]
    assert common_name(hub_tls["listen_certificate"]) == hub_common_name(secrets.run_id)
    assert hub_tls["enable_mtls"] and "connect_certificate" not in hub_tls
    assert common_name(b_tls["connect_certificate"]) == ROUTER_USER == common_name(b_tls["listen_certificate"])
    for user in secrets.passwords:
        if user != ROUTER_USER:
            assert common_name(tmp_path / "a" / "tls" / f"{cert_stem(user)}.pem") == user
    assert not (tmp_path / "a" / "tls" / "router.pem").exists()  # the second router's comes with its config
    assert subject(conf_a["access_control"], ROUTER_USER)["cert_common_names"] == [ROUTER_USER]
    assert subject(conf_b["access_control"], HUB)["cert_common_names"] == [hub_common_name(secrets.run_id)]
    assert "cert_common_names" not in subject(conf_a["access_control"], HUB)  # A's own id: nobody's link


def test_router_config_refuses_a_router_certificate_of_the_wrong_name(tmp_path, ca):
    secrets = secrets_for(write_scenario(tmp_path / "s.yaml", RAW), linked=True)
    write_router_config(secrets, tmp_path / "a", "tls/127.0.0.1:17447", issue_from=ca)
    g5 = Tls(str(ca[0]), str(tmp_path / "a" / "tls" / "agent_G5.pem"), str(tmp_path / "a" / "tls" / "agent_G5.key"))
    with pytest.raises(AccessError, match="common name 'agent/G5', not 'router'"):
        write_router_config(secrets, tmp_path / "b", "tls/127.0.0.1:17448", g5, connect_to="tls/127.0.0.1:17447")
    with pytest.raises(AccessError, match=f"not {hub_common_name(secrets.run_id)!r}"):
        write_router_config(secrets, tmp_path / "a2", "tls/127.0.0.1:17447", g5)


@pytest.mark.parametrize("argv, says", [
    (("--linked", "--listen", "tcp/127.0.0.1:17447"), "plain TCP does not authenticate the hub"),
    (("--listen", "tls/127.0.0.1:17447"), "is a tls/ endpoint: give --tls-ca"),
    (("--tls-ca-key", "ca.key"), "give both"),
    (("--listen", "tcp/127.0.0.1:17447", "--tls-ca", "ca.pem", "--tls-ca-key", "ca.key"), "is not a tls/ endpoint"),
])
def test_router_config_refuses_an_unauthenticated_link_or_half_tls(tmp_path, ca, capsys, monkeypatch, argv, says):
    """Linked routers over plain TCP without ``--insecure-link``, a tls/ endpoint without
    certificates, a CA key without its CA, TLS files for a plain endpoint: one line, exit 2."""
    monkeypatch.chdir(tmp_path)
    f = write_scenario(tmp_path / "s.yaml", RAW)
    assert main(["router-config", str(f), "--out", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1, err


def test_insecure_link_is_allowed_and_says_what_it_does_not_authenticate(tmp_path, capsys):
    f = write_scenario(tmp_path / "s.yaml", RAW)
    assert main(["router-config", str(f), "--out", str(tmp_path / "a"), "--listen", "tcp/127.0.0.1:17447", "--linked",
                 "--insecure-link"]) == 0
    assert "cannot authenticate the hub" in capsys.readouterr().err
    assert main(["router-config", str(tmp_path / "a"), "--out", str(tmp_path / "b"), "--listen",
                 "tcp/127.0.0.1:17448", "--connect-to", "tcp/127.0.0.1:17447"]) == 2  # B too needs it
    assert "--insecure-link" in capsys.readouterr().err
    assert main(["router-config", str(tmp_path / "a"), "--out", str(tmp_path / "b"), "--listen",
                 "tcp/127.0.0.1:17448", "--connect-to", "tcp/127.0.0.1:17447", "--insecure-link"]) == 0
    assert subject(conf_of(tmp_path / "b" / "zenohd.json5")["access_control"], HUB).keys() == {"id", "zids"}


def test_router_config_on_the_command_line_issues_and_prints_the_folder(tmp_path, ca, capsys):
    f = write_scenario(tmp_path / "s.yaml", RAW)
    assert main(["router-config", str(f), "--out", str(tmp_path / "p"), "--listen", "tls/127.0.0.1:17447",
                 "--tls-ca", str(ca[0]), "--tls-ca-key", str(ca[1])]) == 0
    out = capsys.readouterr().out
    assert f"--tls-cert {tmp_path / 'p' / 'tls'}" in out
    assert common_name(tmp_path / "p" / "tls" / "router.pem") == "router"  # a lone router's: no one checks it
