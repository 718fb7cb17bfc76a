"""What every role shares: the topic table, the outgoing-message type and the sans-IO role interface.

A role is a state machine. Shells call ``start``, ``on_message``, ``on_peer`` and
``on_timer`` with the current wall time ``now`` (s, monotonic; the in-process shell uses a
virtual clock) and publish what they return. A role never touches a socket or a session.

``TOPICS`` is the protocol as data, one row per topic (relative to ``tb/<run_id>/``): the
kinds it may carry, who sends it and who reads it. Everything else derives from it: the
kinds a decoder accepts (``kinds_for_topic``), the sender a receiver believes
(``sender_ok``: a message whose ``src`` does not own its topic is rejected as
``wrong_src``), and the router's deny-by-default access control (``testbed.contracts.access``).
In ``pattern``, ``{gen}`` is a generator with an agent, ``{ref}`` the reference machine,
``{role}`` a process (``agent/G2`` spans two key segments) and ``{host}`` a launcher on
another host (``host/b``). Senders and readers are process names, ``agent/{gen}`` (the agent
of the row's generator), or a group: ``agents`` (every agent), ``roles`` (every role of the
run), ``observers`` (the orchestrator and the monitor), ``hosts`` (every launcher), ``{role}``
(the row's process itself), ``{host}`` (the row's launcher). ``how`` is ``put`` (publish /
subscribe), ``query`` (the sender serves a queryable, the readers ask it) or ``liveliness``
(a token). ``max_hz``: the router's cap on one key of the row (``access.rate_caps``, a
minimum spacing of 1 / ``max_hz`` per key and link): for a put row on the sender's puts, for
a query row on each asker's queries. Every row a process other than the plant may write has
one (``writable``; a test holds the table to it), far above the honest rate, and the honest
shells pace their own puts and queries on a capped key ``PACE_FACTOR`` / ``max_hz`` apart
(``pace_interval``, ``shells.pacing``), so the router drops only what a liar sends. The
plant's own topics are not capped (a realtime plant catching up sends frames back to back).
Liveliness tokens cannot be capped at the router: the receivers coalesce a peer's changes
(``shells.inbox``).

A role asks a queryable by returning ``Out(topic, "get", {})``; the replies reach it as
messages on that topic. A role that serves one names it in ``queryable`` and answers in
``answer(topic)``. Lines a role appends to ``notes`` are logged by the shell.
"""

from __future__ import annotations

import re
from functools import lru_cache
from typing import NamedTuple

from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.names import AGENT_TEMPLATE, AGGREGATOR, CENTER, MONITOR, ORCHESTRATOR, PLANT, agent_role
from fedgrid.testbed.contracts.wire import Message


class Out(NamedTuple):
    """A message a role wants published on ``topic``."""

    topic: str
    kind: str
    body: dict
    step: int | None = None
    t: float | None = None


class Topic(NamedTuple):
    """One row of the protocol: a topic, what it carries, who sends it, who reads it."""

    pattern: str
    kinds: frozenset[str]
    senders: tuple[str, ...]
    readers: tuple[str, ...]
    how: str = "put"
    note: str = ""
    max_hz: float | None = None  # the router drops what comes faster on one key of it (access.rate_caps)

    @property
    def writable(self) -> bool:
        """Whether a process other than the plant may write it (put on it, or ask it)."""
        writers = self.readers if self.how == "query" else self.senders
        return self.how != "liveliness" and any(w != PLANT for w in writers)


def _k(*kinds: str) -> frozenset[str]:
    return frozenset(kinds)


# An agent sends one action per frame of the plant: under lockstep two actions of one agent
# less than 0.1 ms apart would need a whole step in between (two router hops and the plant's
# integration), which no machine does. A faster sender floods, and the router drops its
# excess before the plant's link (a flood queued there delays everyone's actions behind it).
# Under realtime, an agent that fell behind and answers two frames within 0.1 ms loses the
# second there: the plant holds its earlier set-point one more step. The plant's own topics
# have no cap: a realtime plant catching up on its clock sends frames back to back.
STEP_HZ = 10_000.0
# The other caps, each far above its honest rate (in brackets), so that a liar's share is
# bounded and an honest sender, pacing itself at PACE_FACTOR / max_hz, is never dropped.
READY_HZ = 100.0  # ctl/ready/<role> (one per sync: 20 a second)
MODEL_HZ = 20.0  # fl/global, fl/update/<gen> (one per round and broadcast attempt: rounds take seconds)
TELEMETRY_HZ = 20.0  # telemetry/<role> (2 a second, and the last one when the role ends)
EVENTS_HZ = 1000.0  # events/<aggregator|orchestrator> (a few at once at a round's or a phase's end)
HOST_HZ = 100.0  # launch/<host>, launched/<host> (a launch per role started; 5 reports a second)
QUERY_HZ = 20.0  # each asker's get grid / get fl/model (at most 2 a second while it waits)
PACE_FACTOR = 2.0  # an honest shell's spacing on a capped key, in units of 1 / max_hz: a slack for jitter


EVENT_SENDERS = (PLANT, AGGREGATOR, ORCHESTRATOR)  # who publishes events, each on events/<its name>
EVENT_TOPICS = tuple(f"events/{who}" for who in EVENT_SENDERS)  # what an observer subscribes to

TOPICS: tuple[Topic, ...] = (
    Topic("ctl/sync", _k("sync"), (PLANT,), ("roles",), note="until every expected role is ready"),
    Topic("ctl/ready/{role}", _k("ready"), ("{role}",), (PLANT,), note="each role's answer to sync",
          max_hz=READY_HZ),
    Topic("ctl/end", _k("end"), (PLANT,), ("roles",), note="at the horizon"),
    Topic("pmu/{gen}", _k("pmu", "pmu_block"), (PLANT,), (AGENT_TEMPLATE,), note="local field wiring"),
    Topic("pdc", _k("pdc", "pdc_block"), (PLANT,), (CENTER, ORCHESTRATOR),
          note="all PMU frames of a step, aligned (a phasor data concentrator); the orchestrator times outages by it"),
    Topic("grid", _k("grid"), (PLANT,), (CENTER,), note="breaker state, versioned"),
    Topic("grid", _k("grid"), (PLANT,), (CENTER, "agents"), how="query", note="the breaker state now",
          max_hz=QUERY_HZ),
    Topic("cmd/{gen}", _k("cmd", "cmd_block"), (CENTER,), (AGENT_TEMPLATE,), note="the centralized law's command",
          max_hz=STEP_HZ),
    Topic("cmd/{ref}", _k("cmd", "cmd_block"), (CENTER,), (PLANT,), note="the reference machine's command",
          max_hz=STEP_HZ),
    Topic("act/{gen}", _k("act", "ack"), (AGENT_TEMPLATE,), (PLANT,), note="the ESS set-point (ack: block collection)",
          max_hz=STEP_HZ),
    Topic("fl/global", _k("fl_global"), (AGGREGATOR,), ("agents",), note="the global model of a round",
          max_hz=MODEL_HZ),
    Topic("fl/update/{gen}", _k("fl_update"), (AGENT_TEMPLATE,), (AGGREGATOR,), note="a locally trained model",
          max_hz=MODEL_HZ),
    Topic("fl/model", _k("fl_global"), (AGGREGATOR,), ("agents",), how="query",
          note="the current global model, for (re)joining agents", max_hz=QUERY_HZ),
    Topic("telemetry/{role}", _k("telemetry"), ("{role}",), ("observers",), note="twice a second",
          max_hz=TELEMETRY_HZ),
    # one key per sender, so that one sender's flood fills its own lane and meets its own cap
    *(Topic(f"events/{who}", _k("event"), (who,), ("observers",), note="each event of the run as it happens",
            max_hz=None if who == PLANT else EVENTS_HZ) for who in EVENT_SENDERS),
    Topic("alive/{role}", _k(), ("{role}",), ("roles", "observers", "hosts"), how="liveliness",
          note="every role process, the orchestrator and the launchers"),
    Topic("launch/{host}", _k("launch"), (ORCHESTRATOR,), ("{host}",),
          note="start or signal a role on another host (testbed host)", max_hz=HOST_HZ),
    Topic("launched/{host}", _k("launched"), ("{host}",), ("observers",),
          note="the launcher's roles and their processes, five times a second and on every change", max_hz=HOST_HZ),
)

OBSERVERS = (ORCHESTRATOR, MONITOR)


def key(run_id: str, topic: str) -> str:
    """The Zenoh key of ``topic`` in run ``run_id``."""
    return f"tb/{run_id}/{topic}"

# What each slot or wildcard of a pattern matches: one key segment, one or more, or a launcher
_SLOTS = {"{gen}": r"(?P<gen>[^/]+)", "{ref}": r"(?P<ref>[^/]+)", "{role}": r"(?P<role>.+)",
          "{host}": r"(?P<host>host/[^/]+)", "**": r".+", "*": r"[^/]+"}
_PIECES = re.compile(r"(\{gen\}|\{ref\}|\{role\}|\{host\}|\*\*|\*)")


@lru_cache(maxsize=1024)
def _regex(pattern: str) -> re.Pattern:
    return re.compile("".join(_SLOTS.get(p, re.escape(p)) for p in _PIECES.split(pattern)) + "$")


def match(pattern: str, topic: str) -> dict[str, str] | None:
    """The one key matcher: whether ``topic`` is a key of ``pattern`` (None if not) and what
    its slots hold. A subscription's wildcards read as Zenoh's: ``*`` is one key segment
    (``pmu/*`` matches ``pmu/G3``), ``**`` one or more (``ctl/ready/**`` matches
    ``ctl/ready/agent/G3``); a ``TOPICS`` row's slots: ``{gen}`` and ``{ref}`` one segment,
    ``{role}`` one or more, ``{host}`` ``host/<name>``. Anything else matches itself."""
    m = _regex(pattern).match(topic)
    return None if m is None else m.groupdict()


def topic_matches(pattern: str, topic: str) -> bool:
    """Whether a subscription ``pattern`` reaches ``topic`` (``match``)."""
    return _regex(pattern).match(topic) is not None


@lru_cache(maxsize=4096)
def _rows(topic: str) -> tuple[tuple[Topic, dict], ...]:
    return tuple((t, slots) for t in TOPICS if (slots := match(t.pattern, topic)) is not None)


def kinds_for_topic(topic: str) -> frozenset[str]:
    """The message kinds a topic may carry (anything else is rejected as wrong_kind)."""
    return frozenset().union(*(t.kinds for t, _ in _rows(topic)))


@lru_cache(maxsize=4096)
def max_hz(topic: str, how: str = "put") -> float | None:
    """The router's cap on ``topic`` for puts (``how="put"``) or queries (``"query"``), None if uncapped."""
    caps = [t.max_hz for t, _ in _rows(topic) if t.how == how and t.max_hz is not None]
    return min(caps) if caps else None


@lru_cache(maxsize=4096)
def pace_interval(topic: str, how: str = "put") -> float | None:
    """How far apart (s) an honest shell spaces its puts or queries on ``topic``:
    ``PACE_FACTOR`` / ``max_hz``, None if uncapped."""
    cap = max_hz(topic, how)
    return None if cap is None else PACE_FACTOR / cap


@lru_cache(maxsize=8192)
def sender_ok(topic: str, src: str) -> bool:
    """Whether process ``src`` owns ``topic`` (may send on it), by ``TOPICS``."""
    for t, slots in _rows(topic):
        for s in t.senders:
            if s in ("{role}", "{host}"):
                if src == slots[s[1:-1]]:
                    return True
            elif s == AGENT_TEMPLATE:
                if src == agent_role(slots["gen"]):
                    return True
            elif s == src:
                return True
    return False


def _no_pulse(now: float | None = None) -> None:
    pass


class Role:
    """Base of every role: answers ``sync`` with ``ready`` and stops on ``end``.

    What a shell may read from a role, and nothing else: ``name``, ``subscriptions``,
    ``queryable``, ``done``, ``failure``, ``stepping``, ``notes`` (taken and cleared), ``events`` (only
    grows: the shell records and publishes the new ones), ``stats()`` (its telemetry) and,
    at the end of its phase, ``outputs()`` (what the run directory keeps of it,
    ``rundir.write_role_outputs``). It drives the role through ``warm_up``, ``start``,
    ``on_message``, ``on_peer``, ``on_timer`` (at ``next_deadline()``), ``answer``,
    ``flooded``, ``work`` / ``take_work``, and sets ``pulse``; the rules of what reaches a
    role are the shells' one ``shells.delivery.Delivery``: a message a role gets comes from
    the owner of its topic (``sender_ok``), so no role checks ``msg.src``."""

    name: str = "role"
    subscriptions: tuple[str, ...] = ("ctl/sync", "ctl/end")
    queryable: str | None = None

    def __init__(self) -> None:
        self.done = False
        self.failure: str | None = None  # why the role's phase could not be run (the process exits 3)
        self.rejected = 0  # messages dropped by the role's own checks (stale, duplicate, unexpected)
        self.notes: list[str] = []  # log lines for the shell to write (and clear)
        self.events: list[Event] = []  # what happened, in order (the shell records and publishes the new ones)
        self.pulse = _no_pulse  # a long computation inside a handler calls it now and then (the shell's heartbeat)

    @property
    def stepping(self) -> bool:
        """Whether the role's phase is under way (the plant: stepping, or done stepping); the
        shell notes when it first is (``started_wall``)."""
        return False

    def outputs(self) -> dict:
        """What the role leaves in the run directory at the end of its phase, by name
        (``rundir.write_role_outputs``): the plant's ``trajectory`` and ``result``, a
        recording agent's ``training_data``; {} for the others."""
        return {}

    def answer(self, topic: str) -> list[Out]:
        """Replies to a query on ``queryable``."""
        return []

    def start(self, now: float) -> list[Out]:
        return []

    def on_message(self, topic: str, msg: Message, now: float) -> list[Out]:
        if msg.kind == "sync":
            return [Out(f"ctl/ready/{self.name}", "ready", {"role": self.name})]
        if msg.kind == "end":
            self.done = True
            return []
        return self.handle(topic, msg, now)

    def handle(self, topic: str, msg: Message, now: float) -> list[Out]:
        self.rejected += 1
        return []

    def work(self, topic: str, msg: Message) -> tuple | None:
        """The heavy, pure computation ``on_message(topic, msg)`` would do, as ``(function,
        args)`` (picklable; None: none). The delivery runs it before it delivers the message
        (on the shell's pool, several roles' at once, or in place with ``pulse`` as a last
        argument) and hands the result back with ``take_work(msg, result)``; the role uses
        it in ``on_message`` for that very message. The result is the same wherever it ran."""
        return None

    def take_work(self, msg: Message, result) -> None:
        pass

    def warm_up(self) -> None:
        """First-use costs of the role's heavy code (numba's kernels), paid once before the
        shell's loop starts, not inside a handler (where they would silence the heartbeat for
        seconds on a loaded machine)."""

    def on_peer(self, peer: str, alive: bool, now: float) -> list[Out]:
        return []

    def flooded(self, topic: str, dropped: int, total: int, now: float) -> list[Out]:
        """The shell dropped ``dropped`` messages on ``topic`` (``total`` so far): more were
        waiting than an honest sender ever has (``shells.inbox``). Default: a log line."""
        self.notes.append(f"flood on {topic}: {dropped} messages dropped ({total} so far)")
        return []

    def on_timer(self, now: float) -> list[Out]:
        return []

    def next_deadline(self) -> float | None:
        return None

    def stats(self) -> dict:
        return {"rejected": self.rejected}
