"""The embedded Zenoh router.

``python -m fedgrid.testbed.shells.router --listen tcp/127.0.0.1:PORT [--secrets-fd N]``: with
``--secrets-fd`` (what ``testbed up`` does) it reads the run's secrets from that inherited pipe,
checks every client's user and password against them (the dictionary lives in an anonymous
in-memory file, never on disk) and enforces the run's deny-by-default access control
(``testbed.contracts.access``) and rate caps (each agent's actions at most ``protocol.STEP_HZ``
a second, ``access.rate_caps``: a flood is dropped here, before it queues ahead of everyone
else's actions on the plant's link); without it the bus is open
(``testbed up --insecure``).
``--config FILE`` runs a router from a ``zenohd`` configuration instead (what ``testbed
router-config`` writes), as a stand-in for an external ``zenohd``, the second of two linked
routers included (its config ``connect``s to the first). With secrets for linked routers
(``access.ROUTER_USER``) the embedded router is the hub: its Zenoh id is ``Secrets.hub_zid``
(it listens on plain TCP: a second router linking to it needs ``router-config
--insecure-link``; over TLS the hub is a ``--config`` router).
SIGUSR1 / SIGUSR2 make it hang (``procutil.install_hang_injection``): it closes its Zenoh
session (it routes nothing more) and its process deadlocks (state ``S``) or spins (``R``).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading

from fedgrid.testbed.contracts.access import AccessError, Secrets, access_control, rate_caps, read_fd
from fedgrid.testbed.shells.bus import zenoh_config
from fedgrid.testbed.shells.procutil import Stop, die_with_parent, install_hang_injection, raise_on_signals

# What the router's log (logs/router.log) records: warnings and every refused sign-in (a wrong
# or missing password). RUST_LOG overrides it; adding
# ``zenoh::net::routing::interceptor::access_control=trace`` records every message the access
# control refuses (``... Username(agent/G5) ... is unauthorized to Put (ingress) on
# tb/<run>/act/G6``), but also every one it allows (~6,000 lines per simulated second of F2).
LOG = "warn,zenoh_transport::unicast::establishment::accept=debug"


def _config(args):
    import zenoh

    if args.config:
        return zenoh.Config.from_file(args.config), None
    if args.secrets_fd is None:
        return zenoh_config("router", listen=args.listen), None
    secrets = Secrets.from_json(read_fd(args.secrets_fd), f"file descriptor {args.secrets_fd}")
    users = os.memfd_create("fedgrid-users", os.MFD_CLOEXEC)
    os.write(users, secrets.users_dictionary().encode())
    return zenoh_config("router", listen=args.listen, users_file=f"/proc/self/fd/{users}",
                        acl=access_control(secrets), downsampling=rate_caps(secrets),
                        zid=secrets.hub_zid() if secrets.linked else None), users


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="testbed.router")
    p.add_argument("--listen", help="the endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--secrets-fd", type=int, help="an inherited pipe with the run's secrets (testbed up)")
    p.add_argument("--config", help="a zenohd configuration file (testbed router-config)")
    args = p.parse_args(argv)
    if not (args.listen or args.config):
        p.error("give --listen or --config")
    die_with_parent()
    raise_on_signals()
    session = None
    try:  # a signal may land anywhere, the start included: always the same clean exit
        import zenoh

        zenoh.init_log_from_env_or(LOG)
        try:
            conf, users = _config(args)
        except (AccessError, OSError, ValueError) as exc:
            print(f"router: {exc}", file=sys.stderr, flush=True)
            return 2
        session = zenoh.open(conf)
        install_hang_injection(before=session.close)  # a deadlocked or spinning router routes nothing
        if users is not None:
            os.close(users)  # read when the session opened
        print(f"router listening on {args.listen or args.config}"
              + (" (authenticated users, deny-by-default access control)" if users is not None or args.config else
                 " (insecure: no authentication, no access control)"), flush=True)
        threading.Event().wait()
    except Stop as stop:
        return stop.exit_code
    finally:
        if session is not None:
            session.close()


if __name__ == "__main__":
    sys.exit(main())
