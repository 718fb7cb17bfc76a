"""``testbed router-config RUN_DIR|SCENARIO --out DIR``: the bus policy of a run, for a router
the testbed does not start (``zenohd``) and for roles on other hosts.

Writes into ``DIR`` (files with secrets are 0600):

- ``zenohd.json5``: the router's configuration: ``--listen`` endpoint, ``usrpwd`` users
  dictionary, the run's deny-by-default ``access_control`` (the same one ``testbed up``'s
  embedded router enforces, generated from the protocol's topic table), and mutual TLS when
  ``--tls-ca/--tls-cert/--tls-key`` are given (the router's certificate);
- ``users.txt``: the dictionary it names;
- ``secrets.json``: every credential of the run, for ``testbed up --connect ... --secrets``;
- ``credentials/<role>.json``: one per process (``agent_G5.json`` for ``agent/G5``), for
  ``testbed node ROLE --credentials`` on the role's host and ``testbed monitor --credentials``.

From a ``SCENARIO`` the run gets a fresh id and fresh passwords; from the ``RUN_DIR`` of a
running ``testbed up`` its own (``secrets.json`` exists while the run runs), so that a
``--remote`` role can be handed its credential.
"""

from __future__ import annotations

import json
from pathlib import Path
from secrets import token_hex

from fedgrid.testbed.contracts.access import SECRETS_FILE, Secrets, access_control, load_secrets, write_private
from fedgrid.testbed.contracts.scenario import load_scenario
from fedgrid.testbed.shells.bus import Tls, config_dict

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def credential_file(user: str) -> str:
    return user.replace("/", "_") + ".json"


def secrets_for(target: Path) -> Secrets:
    """A running run's secrets (``target`` a run directory), or fresh ones for a scenario file."""
    target = Path(target)
    if target.is_dir():
        if not (target / SECRETS_FILE).exists():
            raise FileNotFoundError(f"{target} has no {SECRETS_FILE}: the run is not running, or was started with "
                                    "--insecure")
        return load_secrets(target / SECRETS_FILE)
    scenario = load_scenario(target)
    run_id = f"{scenario.name}_{token_hex(4)}"
    return Secrets.new(run_id, scenario.agents, scenario.reference)


def write_router_config(secrets: Secrets, out: Path, listen: str = DEFAULT_LISTEN, tls: Tls | None = None) -> Path:
    """Write the files listed in the module docstring; returns ``out / "zenohd.json5"``."""
    out = Path(out).resolve()
    users = write_private(out / "users.txt", secrets.users_dictionary())
    conf = config_dict("router", listen=listen, users_file=str(users), tls=tls, acl=access_control(secrets))
    path = out / "zenohd.json5"
    path.write_text(f"// fedgrid run {secrets.run_id}: testbed router-config (zenohd -c {path.name})\n"
                    + json.dumps(conf, indent=1) + "\n")
    write_private(out / SECRETS_FILE, secrets.to_json())
    for user in secrets.passwords:
        write_private(out / "credentials" / credential_file(user), secrets.credential(user).to_json())
    (out / "credentials").chmod(0o700)
    return path
