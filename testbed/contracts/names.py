"""The names of a run, defined once: its phases and its roles (the bus users).

``Phase`` is a ``StrEnum``: a member is its string (``Phase.TRAIN == "train"``), so the
command lines (``--phase``), ``events.jsonl``, ``telemetry.json`` and ``processes.json``
carry the plain strings. A scenario with a training section runs ``collect`` (the training
run, every agent recording its own data), ``train`` (the aggregator and the federation's
clients) and ``execute``; one without, ``execute`` only.

A role's name is its user name on the bus (the ``src`` of every message it sends, its key
in ``secrets.json`` and in the access table): ``plant``, ``center``, ``aggregator`` and
``agent/<gen>`` for the agent (or FL client) of generator ``gen``; ``router``,
``orchestrator`` and ``monitor`` are the other users of a ``testbed up`` bus, and
``host/<name>`` a launcher on another host (``testbed host``: it starts that host's roles).
"""

from __future__ import annotations

from enum import StrEnum


class Phase(StrEnum):
    """A phase of a run, in the order they run."""

    COLLECT = "collect"  # the training run: plant, center and every agent recording its data
    TRAIN = "train"  # the federated training: the aggregator and the clients
    EXECUTE = "execute"  # the scenario itself, every role deploying its mode


PHASES: tuple[Phase, ...] = tuple(Phase)

PLANT = "plant"
CENTER = "center"
AGGREGATOR = "aggregator"
ROUTER = "router"
ORCHESTRATOR = "orchestrator"
MONITOR = "monitor"
AGENT = "agent"  # the kind of every agent/<gen> role (one restart policy for all of them)
AGENT_PREFIX = f"{AGENT}/"


def agent_role(gen: str) -> str:
    """The role name of generator ``gen``'s agent: ``agent/<gen>``."""
    return f"{AGENT_PREFIX}{gen}"


def gen_of(role: str) -> str | None:
    """The generator of an agent's role name (``agent/G3`` -> ``G3``), None for any other role."""
    return role[len(AGENT_PREFIX):] if role.startswith(AGENT_PREFIX) else None


HOST_PREFIX = "host/"


def host_user(name: str) -> str:
    """The bus user of the launcher ``name`` on another host (``testbed host NAME``): ``host/<name>``."""
    return f"{HOST_PREFIX}{name}"


AGENT_TEMPLATE = agent_role("{gen}")  # an agent's role in the topic table (testbed/contracts/protocol.py)
