"""Zenoh sessions for the testbed: configuration, keys, and the embedded router.

Every process is a Zenoh client of one router on loopback (started by ``testbed up``, or an
external ``zenohd`` given with ``--connect``). Multicast scouting is off; the transport lease
is short so that a dead process is noticed within about a second. A secure bus (the default)
adds a user and password per process (``testbed.contracts.access``), checked by the router
against its dictionary and access control; ``tls/HOST:PORT`` endpoints add mutual TLS with a
user-given CA, certificate and key.
"""

from __future__ import annotations

import argparse
import json
import socket
from dataclasses import dataclass
from pathlib import Path

from fedgrid.testbed.contracts.access import AccessError, Credential
from fedgrid.testbed.contracts.protocol import key  # noqa: F401 (the shells' import of it)

LEASE_MS = 1000  # a silent peer is dropped after this
KEEP_ALIVE = 4  # keep-alive messages per lease
CONNECT_TIMEOUT_MS = 5_000  # a client that cannot get in (no router, refused credential) fails after this


@dataclass(frozen=True)
class Tls:
    """Mutual TLS: the CA that signs every certificate, and this process's certificate and key
    (PEM paths), or two folders holding one pair per user (``router-config --tls-ca-key``
    writes ``tls/agent_G5.pem`` and ``tls/agent_G5.key``): each process takes its own."""

    ca: str
    cert: str
    key: str

    def for_user(self, user: str) -> Tls:
        """This process's pair as ``user``, its certificate checked to name ``user`` (the router
        binds every user to a certificate with its name as common name): one clear
        ``AccessError`` instead of a session whose every message the router refuses."""
        import fedgrid.testbed.shells.certs as certs

        cert, private = Path(self.cert), Path(self.key)
        if cert.is_dir():
            cert = cert / f"{certs.cert_stem(user)}.pem"
        if private.is_dir():
            private = private / f"{certs.cert_stem(user)}.key"
        for path in (cert, private):
            if not path.is_file():
                raise AccessError(f"TLS file {path} (for {user}) not found")
        certs.check_cert(cert, user)
        return Tls(self.ca, str(cert), str(private))


def add_tls_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tls-ca", help="mutual TLS (tls/HOST:PORT endpoints): the CA certificate (PEM)")
    p.add_argument("--tls-cert", help="mutual TLS: this process's certificate (PEM), signed by the CA, its common "
                                      "name its user name; or a folder with one per user (USER.pem, agent_G5.pem "
                                      "for agent/G5: router-config --tls-ca-key writes them)")
    p.add_argument("--tls-key", help="mutual TLS: this process's private key (PEM), or a folder with one per user "
                                     "(agent_G5.key)")


def tls_from(args) -> Tls | None:
    given = [args.tls_ca, args.tls_cert, args.tls_key]
    if not any(given):
        return None
    if not all(given):
        raise ValueError("mutual TLS needs all of --tls-ca, --tls-cert and --tls-key")
    if not Path(args.tls_ca).is_file():
        raise ValueError(f"TLS file {args.tls_ca} not found")
    for path in given[1:]:
        if not Path(path).exists():
            raise ValueError(f"TLS file or folder {path} not found")
    return Tls(*(str(Path(x).resolve()) for x in given))


def config_dict(mode: str, connect: str | None = None, listen: str | None = None, credential: Credential | None = None,
                tls: Tls | None = None, users_file: str | None = None, acl: dict | None = None,
                zid: str | None = None, downsampling: list | None = None) -> dict:
    """The Zenoh configuration (the ``zenohd`` JSON5 format) of a testbed client or router. A
    router with ``connect`` links to another router (two hosts) and signs in there with
    ``credential`` while checking its own clients against ``users_file``; it keeps retrying
    that link (Zenoh's router default) instead of giving up. ``zid``: a fixed Zenoh id (the
    hub router of linked routers, which the other knows it by). ``downsampling``: the
    router's rate caps (``access.rate_caps``)."""
    conf: dict = {"mode": mode, "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                  "transport": {"link": {"tx": {"lease": LEASE_MS, "keep_alive": KEEP_ALIVE}}}}
    if zid is not None:
        conf["id"] = zid
    if connect and mode == "router":
        conf["connect"] = {"endpoints": [connect]}
    elif connect:
        conf["connect"] = {"endpoints": [connect], "timeout_ms": CONNECT_TIMEOUT_MS, "exit_on_failure": True}
    if listen:
        conf["listen"] = {"endpoints": [listen]}
    if mode == "router":
        conf["adminspace"] = {"enabled": False}
    usrpwd: dict = {}
    if credential is not None:
        usrpwd.update(user=credential.user, password=credential.password)
    if users_file is not None:
        usrpwd["dictionary_file"] = users_file
    if usrpwd:
        conf["transport"]["auth"] = {"usrpwd": usrpwd}
    if tls is not None:
        conf["transport"]["link"]["tls"] = {"root_ca_certificate": tls.ca, "enable_mtls": True}
        for side in ("listen",) * (mode == "router") + ("connect",) * bool(connect):
            conf["transport"]["link"]["tls"].update({f"{side}_certificate": tls.cert, f"{side}_private_key": tls.key})
    if acl is not None:
        conf["access_control"] = acl
    if downsampling:
        conf["downsampling"] = downsampling
    return conf


def zenoh_config(mode: str, **kw):
    import zenoh

    return zenoh.Config.from_json5(json.dumps(config_dict(mode, **kw)))


def open_client(endpoint: str, credential: Credential | None = None, tls: Tls | None = None):
    import zenoh

    if tls is not None and credential is not None:  # its own pair, naming its user
        tls = tls.for_user(credential.user)
    elif tls is not None and (Path(tls.cert).is_dir() or Path(tls.key).is_dir()):
        raise AccessError("a folder of TLS certificates needs a credential (it picks the user's pair)")
    return zenoh.open(zenoh_config("client", connect=endpoint, credential=credential, tls=tls))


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
