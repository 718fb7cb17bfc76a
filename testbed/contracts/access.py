"""Who may do what on a run's bus: per-run credentials and the router's access control.

Every process of a run is a Zenoh user named after it (``plant``, ``center``, ``aggregator``,
``agent/G2`` ..., ``orchestrator``, ``monitor``, which may only read, and ``host/<name>`` for
each launcher on another host, ``testbed host``) with a fresh random password per run
(``Secrets.new``). The router checks the passwords (Zenoh's ``usrpwd``) and
enforces ``access_control``: deny by default, and one allow rule per user and message kind,
**generated from the protocol's topic table** (``protocol.TOPICS``): a user may put only what
it sends, subscribe to or query only what it reads, serve only its queryable and declare only
its own liveliness token, all under the run's key prefix ``tb/<run_id>/``.

A run over two linked routers (two hosts: router B ``connect``s to router A, the run's hub)
has one more user, ``router`` (``Secrets.new(..., linked=True)``), the one B presents to A.
Zenoh's ``usrpwd`` authenticates only the side that opens a link, so A knows B by that user
name; over mutual TLS (``access_control(..., certs=True, hub_tls=True)``) A also requires B's
certificate to name ``router`` and B knows A by a certificate naming ``hub_common_name(run)``
(and its Zenoh id, fixed in A's configuration: ``Secrets.hub_zid``, derived from the router's
password). Over plain TCP B knows A by that id only, which nothing authenticates
(``router-config`` allows it only with ``--insecure-link``). Both may do everything under
``tb/<run_id>/`` on that link (``ROUTER_LINK``); each client stays held by its own router's
rules, on the way in and on the way out. Over TLS every user's subject also requires a
certificate whose common name is its user name (``certs=True``).

The secrets file (``secrets.json``, mode 0600) holds every password of a run; nothing else in
a run directory, its logs or its events ever does. A process gets its own ``Credential``
through an inherited pipe (``testbed up``) or a 0600 file (``testbed router-config`` writes
one per role for other hosts), never on its command line or in its environment.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets as token_source
import stat
from dataclasses import dataclass
from pathlib import Path

from fedgrid.plant.atomic_file import write_atomic
from fedgrid.testbed.contracts.names import (
    AGENT_TEMPLATE,
    AGGREGATOR,
    CENTER,
    HOST_PREFIX,
    MONITOR,
    ORCHESTRATOR,
    PLANT,
    agent_role,
    host_user,
)
from fedgrid.testbed.contracts.protocol import OBSERVERS, TOPICS, Topic, key

SECRETS_FILE = "secrets.json"
READ_ONLY = MONITOR  # the observer's user: reads telemetry, events and liveliness, publishes nothing
PASSWORD_BYTES = 24  # of randomness per password (32 url-safe characters)
ROUTER_USER = "router"  # what a router linking to the run's hub router signs in as (two linked routers)


class AccessError(ValueError):
    """A credential or secrets file that cannot be used (missing, malformed, readable by others)."""


@dataclass(frozen=True)
class Credential:
    """What one process holds: its user name (= its process name), password and run."""

    user: str
    password: str
    run_id: str

    def to_json(self) -> str:
        return json.dumps({"user": self.user, "password": self.password, "run_id": self.run_id})

    @classmethod
    def from_json(cls, text: str, where: str = "credential") -> Credential:
        try:
            raw = json.loads(text)
            return cls(str(raw["user"]), str(raw["password"]), str(raw["run_id"]))
        except (ValueError, KeyError, TypeError):
            raise AccessError(f"{where}: not a credential (a JSON object with user, password and run_id)") from None

    def __repr__(self) -> str:  # never print a password
        return f"Credential(user={self.user!r}, run_id={self.run_id!r})"


@dataclass(frozen=True)
class Secrets:
    """Every credential of one run, and what the access control is generated from."""

    run_id: str
    agents: tuple[str, ...]  # the generators with an agent
    reference: str  # the reference machine
    passwords: dict  # user -> password

    @classmethod
    def new(cls, run_id: str, agents: tuple[str, ...], reference: str, linked: bool = False,
            hosts: tuple[str, ...] = ()) -> Secrets:
        """Fresh passwords for every process; ``linked``: and for a second router (``ROUTER_USER``);
        ``hosts``: and for a launcher on each of these hosts (``host/<name>``)."""
        for name in hosts:
            if not name or not all(c.isalnum() or c in "-_" for c in name):
                raise AccessError(f"host name {name!r}: letters, digits, - and _ only")
        users = (*run_roles(agents), ORCHESTRATOR, READ_ONLY, *((ROUTER_USER,) if linked else ()),
                 *(host_user(h) for h in hosts))
        return cls(run_id, tuple(agents), reference, {u: token_source.token_urlsafe(PASSWORD_BYTES) for u in users})

    def credential(self, user: str) -> Credential:
        if user not in self.passwords:
            raise AccessError(f"no credential for {user!r} in run {self.run_id}")
        return Credential(user, self.passwords[user], self.run_id)

    @property
    def hosts(self) -> tuple[str, ...]:
        """The launchers' users (``host/<name>``) of the run."""
        return tuple(u for u in self.passwords if u.startswith(HOST_PREFIX))

    @property
    def linked(self) -> bool:
        """Whether the run may span two linked routers (it has a ``ROUTER_USER``)."""
        return ROUTER_USER in self.passwords

    def hub_zid(self) -> str:
        """The Zenoh id of a linked run's hub router (router A): 32 hex digits, the first not 0."""
        if not self.linked:
            raise AccessError(f"run {self.run_id} has no {ROUTER_USER!r} user: it is not a run of linked routers")
        digest = hashlib.sha256(f"fedgrid hub router {self.run_id} {self.passwords[ROUTER_USER]}".encode()).hexdigest()
        return "1" + digest[1:32] if digest[0] == "0" else digest[:32]

    def users_dictionary(self, without: tuple[str, ...] = ()) -> str:
        """The router's ``usrpwd`` dictionary: ``user:password`` lines (but ``without``'s)."""
        return "".join(f"{u}:{p}\n" for u, p in self.passwords.items() if u not in without)

    def to_json(self) -> str:
        return json.dumps({"run_id": self.run_id, "agents": list(self.agents), "reference": self.reference,
                           "passwords": self.passwords}, indent=1)

    @classmethod
    def from_json(cls, text: str, where: str = "secrets") -> Secrets:
        try:
            raw = json.loads(text)
            return cls(str(raw["run_id"]), tuple(raw["agents"]), str(raw["reference"]),
                       {str(u): str(p) for u, p in raw["passwords"].items()})
        except (ValueError, KeyError, TypeError, AttributeError):
            raise AccessError(f"{where}: not a secrets file (run_id, agents, reference, passwords)") from None

    def __repr__(self) -> str:
        return f"Secrets(run_id={self.run_id!r}, users={sorted(self.passwords)})"


def run_roles(agents: tuple[str, ...]) -> tuple[str, ...]:
    """The role processes of a run: plant, center, aggregator and every agent."""
    return (PLANT, CENTER, AGGREGATOR, *(agent_role(g) for g in agents))


# --- files -------------------------------------------------------------------------------------


def credential_file(user: str) -> str:
    """The name of ``user``'s credential file in a ``credentials/`` folder: ``agent_G5.json``
    for ``agent/G5``, ``host_b.json`` for ``host/b``."""
    return user.replace("/", "_") + ".json"


def write_private(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` readable by its owner only (0600), atomically."""
    return write_atomic(path, text, mode=0o600)


def read_private(path: Path) -> str:
    """The text of a secret file; refuses one that others may read."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise AccessError(f"{path} is readable by others (mode {stat.S_IMODE(mode):04o}): chmod 600 it")
        return path.read_text()
    except OSError as exc:
        raise AccessError(f"cannot read {path}: {exc.strerror}") from None


def load_secrets(path: Path) -> Secrets:
    return Secrets.from_json(read_private(path), str(path))


def load_credential(path: Path) -> Credential:
    return Credential.from_json(read_private(path), str(path))


def read_fd(fd: int) -> str:
    """What an inherited pipe holds (read to its end, then closed)."""
    chunks = []
    try:
        while chunk := os.read(fd, 65536):
            chunks.append(chunk)
    except OSError as exc:
        raise AccessError(f"cannot read file descriptor {fd}: {exc.strerror}") from None
    finally:
        try:
            os.close(fd)
        except OSError:
            pass
    return b"".join(chunks).decode(errors="replace")


def read_credential_fd(fd: int) -> Credential:
    """A credential handed through an inherited pipe."""
    return Credential.from_json(read_fd(fd), f"file descriptor {fd}")


# --- the access control, from the topic table ---------------------------------------------------

# (Zenoh message, flow) pairs at the router. A sender also hears of the subscribers and
# queryables of its keys (declare_* egress): a Zenoh client publishes only where one matches,
# and a reader of every instance subscribes with a wildcard (``act/*``), hence HEAR below.
PUT = {"send": (("put", "ingress"), ("declare_subscriber", "egress")),
       "read": (("declare_subscriber", "ingress"), ("put", "egress"))}
HEAR = (("declare_subscriber", "egress"),)
QUERY = {"send": (("declare_queryable", "ingress"), ("query", "egress"), ("reply", "ingress")),
         "read": (("query", "ingress"), ("reply", "egress"), ("declare_queryable", "egress"))}
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                "liveliness_query", "declare_liveliness_subscriber")
LIVELINESS = {"send": (("liveliness_token", "ingress"),),
              "read": (("declare_liveliness_subscriber", "ingress"), ("liveliness_token", "egress"),
                       ("liveliness_query", "ingress"), ("reply", "egress"))}
_HOW = {"put": PUT, "query": QUERY, "liveliness": LIVELINESS}


def _instances(row: Topic, agents: tuple[str, ...], reference: str, speakers: tuple[str, ...],
               hosts: tuple[str, ...]):
    """(concrete topic, slot bindings) for every instance of a row in this run."""
    if "{host}" in row.pattern:
        return [(row.pattern.replace("{host}", h), {"host": h}) for h in hosts]
    if "{gen}" in row.pattern:
        return [(row.pattern.replace("{gen}", g), {"gen": g}) for g in agents]
    if "{ref}" in row.pattern:
        return [(row.pattern.replace("{ref}", reference), {"ref": reference})]
    if "{role}" in row.pattern:
        return [(row.pattern.replace("{role}", r), {"role": r}) for r in speakers]
    return [(row.pattern, {})]


def _who(token: str, slots: dict, agents: tuple[str, ...], hosts: tuple[str, ...]) -> tuple[str, ...]:
    if token == AGENT_TEMPLATE:
        return (agent_role(slots["gen"]),)
    if token in ("{role}", "{host}"):
        return (slots[token[1:-1]],)
    if token == "hosts":
        return hosts
    if token == "agents":
        return tuple(agent_role(g) for g in agents)
    if token == "roles":
        return run_roles(agents)
    if token == "observers":
        return OBSERVERS
    return (token,)


def _wildcard(pattern: str, reference: str) -> str:
    """The key a reader of every instance of a row subscribes with (``act/*``, ``telemetry/**``)."""
    return pattern.replace("{gen}", "*").replace("{ref}", reference).replace("{role}", "**").replace("{host}", "host/*")


def grants(secrets: Secrets) -> dict[str, dict[tuple[str, str], set[str]]]:
    """user -> (Zenoh message, flow) -> the keys it is allowed on, from ``TOPICS``."""
    agents, ref, hosts = secrets.agents, secrets.reference, secrets.hosts
    speakers = (*run_roles(agents), ORCHESTRATOR, *hosts)  # who may hold a ``{role}`` topic (the monitor never does)
    out: dict[str, dict[tuple[str, str], set[str]]] = {u: {} for u in secrets.passwords}

    def allow(user: str, what: tuple, topic_key: str) -> None:
        if user in out:
            for pair in what:
                out[user].setdefault(pair, set()).add(key(secrets.run_id, topic_key))

    for row in TOPICS:
        how = _HOW[row.how]
        for topic, slots in _instances(row, agents, ref, speakers, hosts):
            for token in row.senders:
                for user in _who(token, slots, agents, hosts):
                    allow(user, how["send"], topic)
                    if row.how == "put":
                        allow(user, HEAR, _wildcard(row.pattern, ref))
            for token in row.readers:
                binds = token in (AGENT_TEMPLATE, "{role}", "{host}")
                for user in _who(token, slots, agents, hosts):
                    allow(user, how["read"], topic if binds else _wildcard(row.pattern, ref))
    return out


def rate_caps(secrets: Secrets) -> list[dict]:
    """The router's ``downsampling`` section: on every key of a row with ``max_hz``, what
    comes in faster than that (less than 1 / ``max_hz`` s after the last message it let
    through on that key, from the same link) is dropped on arrival, before it is queued
    towards any reader: puts on a put row, queries on a query row (each asker's). Zenoh keeps
    the time per rule, so each key has a rule of its own. Every row a process other than the
    plant may write (``Topic.writable``) has a cap (``tests/unit/test_pacing.py``)."""
    agents, ref, hosts = secrets.agents, secrets.reference, secrets.hosts
    speakers = (*run_roles(agents), ORCHESTRATOR, *hosts)
    out = []
    for how, item in (("put", "puts"), ("query", "queries")):
        rules = [{"key_expr": key(secrets.run_id, topic), "freq": row.max_hz}
                 for row in TOPICS if row.max_hz is not None and row.how == how
                 for topic, _ in _instances(row, agents, ref, speakers, hosts)]
        if rules:
            out.append({"id": item, "flows": ["ingress"], "messages": [how], "rules": rules})
    return out


ROUTER_LINK = "router_link"  # the rule and policy of the router-to-router link
HUB = "hub_router"  # the subject of the hub's side of that link
HUB_CN_PREFIX = "hub/"  # of the hub's certificate's common name (``hub_common_name``)


def _rule_id(user: str, message: str, flow: str) -> str:
    return f"{user.replace('/', '_')}:{message}:{flow}"


def hub_common_name(run_id: str) -> str:
    """The common name of the certificate of a linked run's hub router (router A): no user
    holds it, and it names the run, so that a hub of another run under the same CA is not
    taken for this one."""
    return f"{HUB_CN_PREFIX}{run_id}"


def access_control(secrets: Secrets, certs: bool = False, hub_tls: bool = False) -> dict:
    """The router's ``access_control`` section: deny by default, ``grants`` allowed.

    ``certs`` (the router's clients come over mutual TLS): each user's subject is its user
    name **and** a certificate of the CA whose common name is that name, so that a password
    with another role's certificate matches no subject (every message refused). ``hub_tls``
    (the second of linked routers, its link to the hub over mutual TLS): the hub's subject is
    a certificate with ``hub_common_name`` (and its Zenoh id); without it the hub is known by
    its Zenoh id only, which plain TCP does not authenticate."""
    rules, subjects, policies = [], [], []
    for user, by_pair in grants(secrets).items():
        ids = []
        for (message, flow), keys in sorted(by_pair.items()):
            rid = _rule_id(user, message, flow)
            rules.append({"id": rid, "messages": [message], "flows": [flow], "permission": "allow",
                          "key_exprs": sorted(keys)})
            ids.append(rid)
        sid = user.replace("/", "_")
        subjects.append({"id": sid, "usernames": [user], **({"cert_common_names": [user]} if certs else {})})
        if ids:
            policies.append({"id": sid, "rules": ids, "subjects": [sid]})
    if secrets.linked:  # the router-to-router link: A knows B by its user (and certificate), B knows A by its
        # certificate and Zenoh id (over TLS) or by its Zenoh id only (plain TCP)
        rules.append({"id": ROUTER_LINK, "messages": list(ALL_MESSAGES), "flows": ["ingress", "egress"],
                      "permission": "allow", "key_exprs": [key(secrets.run_id, "**")]})
        subjects.append({"id": HUB, "zids": [secrets.hub_zid()],
                         **({"cert_common_names": [hub_common_name(secrets.run_id)]} if hub_tls else {})})
        policies.append({"id": ROUTER_LINK, "rules": [ROUTER_LINK], "subjects": [ROUTER_USER, HUB]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
