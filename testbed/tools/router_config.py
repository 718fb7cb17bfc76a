"""``testbed router-config RUN_DIR|SCENARIO --out DIR``: the bus policy of a run, for a router
the testbed does not start (``zenohd``) and for roles on other hosts.

Writes into ``DIR`` (files with secrets are 0600):

- ``zenohd.json5``: the router's configuration: ``--listen`` endpoint, ``usrpwd`` users
  dictionary, the run's deny-by-default ``access_control`` (the same one ``testbed up``'s
  embedded router enforces, generated from the protocol's topic table), its rate caps
  (``access.rate_caps``: each agent's actions at most ``protocol.STEP_HZ`` a second), and
  mutual TLS when ``--tls-ca/--tls-cert/--tls-key`` are given (the router's certificate);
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
--listen tcp/A:7447 --linked``, then ``testbed router-config a/ --out b/ --listen tcp/B:7447
--connect-to tcp/A:7447``.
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


def write_router_config(secrets: Secrets, out: Path, listen: str = DEFAULT_LISTEN, tls: Tls | None = None,
                        connect_to: str | None = None) -> Path:
    """Write the files listed in the module docstring; returns ``out / "zenohd.json5"``.
    ``connect_to``: this is the second of two linked routers, linking to the hub at that endpoint."""
    out = Path(out).resolve()
    if connect_to is not None and not secrets.linked:
        raise AccessError(f"run {secrets.run_id} has no {ROUTER_USER!r} user for a second router: write the hub's "
                          "configuration with --linked (secrets_for(SCENARIO, linked=True)), then this one from its "
                          "--out directory")
    # B signs in to A as the router; nobody signs in to B so
    users = write_private(out / "users.txt", secrets.users_dictionary((ROUTER_USER,) if connect_to else ()))
    link = {"connect": connect_to, "credential": secrets.credential(ROUTER_USER)} if connect_to is not None else \
        {"zid": secrets.hub_zid()} if secrets.linked else {}
    conf = config_dict("router", listen=listen, users_file=str(users), tls=tls, acl=access_control(secrets),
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
