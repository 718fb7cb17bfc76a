"""``testbed router-config RUN_DIR|SCENARIO --out DIR``: the bus policy of a run, for a router
the testbed does not start (``zenohd``) and for roles on other hosts.

Writes into ``DIR`` (files with secrets are 0600):

- ``zenohd.json5``: the router's configuration: ``--listen`` endpoint, ``usrpwd`` users
  dictionary, the run's deny-by-default ``access_control`` (the same one ``testbed up``'s
  embedded router enforces, generated from the protocol's topic table), its rate caps
  (``access.rate_caps``: each agent's actions at most ``protocol.STEP_HZ`` a second), and
  mutual TLS when ``--tls-ca/--tls-cert/--tls-key`` are given (the router's certificate),
  every user then bound to a certificate naming it (``access.access_control(certs=True)``);
- ``tls/``: with ``--tls-ca CA --tls-ca-key KEY``, a certificate and key per process
  (``agent_G5.pem``, ``agent_G5.key``: common name ``agent/G5``) and the router's (``hub.pem``
  for a hub, ``router.pem`` otherwise, its listening host as alternative name), issued by
  ``shells.certs``;
- ``users.txt``: the dictionary it names;
- ``secrets.json``: every credential of the run, for ``testbed up --connect ... --secrets``;
- ``credentials/<user>.json``: one per process (``agent_G5.json`` for ``agent/G5``) and per
  launcher of another host (``--hosts b``: ``host_b.json``), for ``testbed host b
  --credentials DIR/credentials`` on that host (it hands its roles theirs) and ``testbed
  monitor --credentials``.

From a ``SCENARIO`` the run gets a fresh id and fresh passwords; from the ``RUN_DIR`` of a
running ``testbed up`` its own (``secrets.json`` exists while the run runs), so that a
``--remote`` role can be handed its credential.

Two linked routers (two hosts, each with its roles): the first (A, the hub) from fresh
secrets with a router user (``secrets_for(SCENARIO, linked=True)``), its config carrying a
fixed Zenoh id; the second (B) from A's output directory (its ``secrets.json``) with
``connect_to`` A's endpoint: B links to A as the ``router`` user and checks its own clients
against the same dictionary, the router user left out, and access control
(``access.access_control``, which lets the link carry everything of the run). B's
``zenohd.json5`` holds that password: 0600. The roles on B's host connect to B with their
files from B's ``credentials/``. The command: ``testbed router-config SCENARIO --out a/
--listen tls/A:7447 --linked --tls-ca CA --tls-ca-key KEY``, then ``testbed router-config a/
--out b/ --listen tls/B:7447 --connect-to tls/A:7447 --tls-ca CA --tls-ca-key KEY``: A's
certificate names ``hub/<run>``, B's ``router``, and each side's access control requires the
other's. Over ``tcp/`` endpoints both commands need ``--insecure-link``: B then trusts the
hub's Zenoh id, which plain TCP does not authenticate, and nothing is encrypted.
"""

from __future__ import annotations

import json
from pathlib import Path
from secrets import token_hex

from fedgrid.testbed.contracts.access import (
    ROUTER_USER,
    SECRETS_FILE,
    AccessError,
    Secrets,
    access_control,
    credential_file,
    hub_common_name,
    load_secrets,
    rate_caps,
    write_private,
)
from fedgrid.testbed.contracts.scenario import load_scenario
from fedgrid.testbed.shells.bus import Tls, config_dict

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def secrets_for(target: Path, linked: bool = False, hosts: tuple[str, ...] = ()) -> Secrets:
    """A running run's secrets (``target`` a run directory, or the output directory of an
    earlier ``router-config``), or fresh ones for a scenario file (``linked``: with a user
    for a second router, ``access.ROUTER_USER``; ``hosts``: one for a launcher on each)."""
    target = Path(target)
    if target.is_dir():
        if hosts:
            raise AccessError(f"--hosts makes new credentials: give the scenario file, not {target}")
        if not (target / SECRETS_FILE).exists():
            raise FileNotFoundError(f"{target} has no {SECRETS_FILE}: the run is not running, or was started with "
                                    "--insecure")
        return load_secrets(target / SECRETS_FILE)
    scenario = load_scenario(target)
    run_id = f"{scenario.name}_{token_hex(4)}"
    return Secrets.new(run_id, scenario.agents, scenario.reference, linked=linked, hosts=hosts)


def endpoint_host(endpoint: str) -> str:
    """The host of a ``proto/HOST:PORT`` endpoint (``[::1]`` without its brackets)."""
    try:
        _, address = endpoint.split("/", 1)
        host, _ = address.split("#", 1)[0].rsplit(":", 1)
    except ValueError:
        raise AccessError(f"endpoint {endpoint!r}: expected PROTO/HOST:PORT, e.g. tls/10.0.0.1:7447") from None
    return host.strip("[]")


def _is_tls(endpoint: str | None) -> bool:
    return endpoint is not None and endpoint.startswith("tls/")


def write_router_config(secrets: Secrets, out: Path, listen: str = DEFAULT_LISTEN, tls: Tls | None = None,
                        connect_to: str | None = None, issue_from: tuple[Path, Path] | None = None,
                        insecure_link: bool = False) -> Path:
    """Write the files listed in the module docstring; returns ``out / "zenohd.json5"``.
    ``connect_to``: this is the second of two linked routers, linking to the hub at that endpoint.
    ``tls``: the CA and the router's certificate and key; ``issue_from`` (CA certificate, CA
    key): issue the router's certificate (unless ``tls`` gives one) and one per user into
    ``out/tls/``. Over mutual TLS every user is bound to a certificate naming it, and the
    hub and the second router to theirs (``access.access_control``). Linked routers over plain
    TCP are refused unless ``insecure_link``: there the second router knows the hub by a Zenoh
    id anyone may claim, and nothing is encrypted."""
    import fedgrid.testbed.shells.certs as certs

    out = Path(out).resolve()
    if connect_to is not None and not secrets.linked:
        raise AccessError(f"run {secrets.run_id} has no {ROUTER_USER!r} user for a second router: write the hub's "
                          "configuration with --linked (secrets_for(SCENARIO, linked=True)), then this one from its "
                          "--out directory")
    hub = secrets.linked and connect_to is None
    if secrets.linked and not insecure_link:
        plain = [e for e in ((listen,) if hub else (connect_to,)) if not _is_tls(e)]
        if plain:
            raise AccessError(f"linked routers over {plain[0]}: plain TCP does not authenticate the hub to the second "
                              "router (it trusts a Zenoh id anyone may claim) and encrypts nothing; link them over "
                              "tls/ endpoints with --tls-ca and --tls-ca-key (or --tls-cert/--tls-key), or accept "
                              "that on a trusted network with --insecure-link")
    uses_tls = _is_tls(listen) or _is_tls(connect_to)
    if (tls is not None or issue_from is not None) and not uses_tls:
        raise AccessError(f"TLS files given but {listen} is not a tls/ endpoint (nor --connect-to)")
    own_cn = hub_common_name(secrets.run_id) if hub else ROUTER_USER if connect_to is not None else None
    if issue_from is not None:
        ca = certs.load_ca(*issue_from)
        folder = out / "tls"
        for user in secrets.passwords:
            if user != ROUTER_USER:  # the second router's is issued with its own configuration
                certs.issue(ca, user, folder, certs.cert_stem(user))
        if tls is None:
            name = own_cn or "router"
            pem, key_path = certs.issue(ca, name, folder, certs.cert_stem(name.split("/")[0]),
                                        hosts=(endpoint_host(listen),))
            tls = Tls(str(Path(issue_from[0]).resolve()), str(pem), str(key_path))
    if uses_tls and tls is None:
        raise AccessError(f"{listen if _is_tls(listen) else connect_to} is a tls/ endpoint: give --tls-ca with "
                          "--tls-ca-key (issue the certificates) or with --tls-cert and --tls-key (the router's)")
    if tls is not None and own_cn is not None:  # what the other router's access control checks
        certs.check_cert(Path(tls.cert), own_cn, Path(tls.ca))
    # B signs in to A as the router; nobody signs in to B so
    users = write_private(out / "users.txt", secrets.users_dictionary((ROUTER_USER,) if connect_to else ()))
    link = {"connect": connect_to, "credential": secrets.credential(ROUTER_USER)} if connect_to is not None else \
        {"zid": secrets.hub_zid()} if secrets.linked else {}
    acl = access_control(secrets, certs=_is_tls(listen), hub_tls=_is_tls(connect_to))
    conf = config_dict("router", listen=listen, users_file=str(users), tls=tls, acl=acl,
                       downsampling=rate_caps(secrets), **link)
    path = out / "zenohd.json5"
    text = (f"// fedgrid run {secrets.run_id}: testbed router-config (zenohd -c {path.name})\n"
            + json.dumps(conf, indent=1) + "\n")
    if connect_to is not None:  # it holds the router's password
        write_private(path, text)
    else:
        path.write_text(text)
    write_private(out / SECRETS_FILE, secrets.to_json())
    for user in secrets.passwords:
        if user != ROUTER_USER:  # a router's, not a process's: only in B's zenohd.json5
            write_private(out / "credentials" / credential_file(user), secrets.credential(user).to_json())
    (out / "credentials").chmod(0o700)
    return path
