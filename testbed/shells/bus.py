"""Zenoh sessions for the testbed: configuration, keys, and the embedded router.

Every process is a Zenoh client of one router on loopback (started by ``testbed up``, or an
external ``zenohd`` given with ``--connect``). Multicast scouting is off; the transport lease
is short so that a dead process is noticed within about a second.
"""

from __future__ import annotations

import json
import socket

LEASE_MS = 1000  # a silent peer is dropped after this
KEEP_ALIVE = 4  # keep-alive messages per lease


def key(run_id: str, topic: str) -> str:
    return f"tb/{run_id}/{topic}"


def zenoh_config(mode: str, connect: str | None = None, listen: str | None = None):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    conf.insert_json5("transport/link/tx/keep_alive", str(KEEP_ALIVE))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if mode == "router":
        conf.insert_json5("adminspace/enabled", "false")
    return conf


def open_client(endpoint: str):
    import zenoh

    return zenoh.open(zenoh_config("client", connect=endpoint))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_accepts(port: int, timeout: float = 0.2) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=timeout):
            return True
    except OSError:
        return False
