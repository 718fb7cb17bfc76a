"""The embedded Zenoh router: ``python -m fedgrid.testbed.shells.router --listen tcp/127.0.0.1:PORT``."""

from __future__ import annotations

import argparse
import sys
import threading

from fedgrid.testbed.shells.bus import zenoh_config
from fedgrid.testbed.shells.procutil import Stop, die_with_parent, raise_on_signals


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="testbed.router")
    p.add_argument("--listen", required=True)
    args = p.parse_args(argv)
    die_with_parent()
    raise_on_signals()
    session = None
    try:  # a signal may land anywhere, the start included: always the same clean exit
        import zenoh

        session = zenoh.open(zenoh_config("router", listen=args.listen))
        print(f"router listening on {args.listen}", flush=True)
        threading.Event().wait()
    except Stop as stop:
        return stop.exit_code
    finally:
        if session is not None:
            session.close()


if __name__ == "__main__":
    sys.exit(main())
