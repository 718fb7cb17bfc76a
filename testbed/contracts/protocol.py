"""What every role shares: topics, the outgoing-message type and the sans-IO role interface.

A role is a state machine. Shells call ``start``, ``on_message``, ``on_peer`` and
``on_timer`` with the current wall time ``now`` (s, monotonic; the in-process shell uses a
virtual clock) and publish what they return. A role never touches a socket or a session.

Topics are relative to ``tb/<run_id>/``:

| topic | kind | from -> to |
| --- | --- | --- |
| ``ctl/sync`` | sync | plant -> all, until every expected role is ready |
| ``ctl/ready`` | ready | each role -> plant |
| ``ctl/end`` | end | plant -> all, at the horizon |
| ``pmu/<Gi>`` | pmu | plant -> agent Gi (local field wiring) |
| ``pdc`` | pdc | plant -> center: all PMU frames of a step, aligned (a phasor data concentrator) |
| ``grid`` | grid | plant -> center (breaker state, versioned) |
| ``cmd/<Gi>`` | cmd | center -> agent Gi (``cmd/G1`` -> plant) |
| ``act/<Gi>`` | act | agent Gi -> plant |
| ``pmu/<Gi>``, ``pdc``, ``cmd/<Gi>``, ``act/<Gi>`` | pmu_block, pdc_block, cmd_block, ack | the same paths, block collection |
| ``fl/global`` | fl_global | aggregator -> agents: the global model of a round |
| ``fl/update/<Gi>`` | fl_update | agent Gi -> aggregator: its locally trained model |
| ``fl/model`` | fl_global | queryable of the aggregator: the current global model, for (re)joining agents |
| ``telemetry/<role>`` | telemetry | any -> observers |
| ``events`` | event | plant, orchestrator -> observers: each event of the run as it happens |
| ``alive/<role>`` | (liveliness token) | every process |

A role asks a queryable by returning ``Out(topic, "get", {})``; the replies reach it as
messages on that topic. A role that serves one names it in ``queryable`` and answers in
``answer(topic)``. Lines a role appends to ``notes`` are logged by the shell.
"""

from __future__ import annotations

from typing import NamedTuple

from fedgrid.testbed.contracts.wire import Message


class Out(NamedTuple):
    """A message a role wants published on ``topic``."""

    topic: str
    kind: str
    body: dict
    step: int | None = None
    t: float | None = None


def topic_matches(pattern: str, topic: str) -> bool:
    """``pmu/*`` matches ``pmu/G3``; otherwise exact."""
    if pattern.endswith("/*"):
        return topic.startswith(pattern[:-1]) and "/" not in topic[len(pattern) - 1:]
    return pattern == topic


def kinds_for_topic(topic: str) -> frozenset[str]:
    """The message kinds a topic may carry (anything else is rejected as wrong_kind)."""
    head = topic.split("/", 1)[0]
    if topic == "ctl/sync":
        return frozenset({"sync"})
    if topic == "ctl/ready":
        return frozenset({"ready"})
    if topic == "ctl/end":
        return frozenset({"end"})
    if topic in ("fl/global", "fl/model"):
        return frozenset({"fl_global"})
    if topic.startswith("fl/update/"):
        return frozenset({"fl_update"})
    return _KINDS.get(head, frozenset())


_KINDS = {"pmu": frozenset({"pmu", "pmu_block"}), "pdc": frozenset({"pdc", "pdc_block"}), "grid": frozenset({"grid"}),
          "cmd": frozenset({"cmd", "cmd_block"}), "act": frozenset({"act", "ack"}),
          "telemetry": frozenset({"telemetry"}), "events": frozenset({"event"})}


class Role:
    """Base of every role: answers ``sync`` with ``ready`` and stops on ``end``."""

    name: str = "role"
    subscriptions: tuple[str, ...] = ("ctl/sync", "ctl/end")
    queryable: str | None = None

    def __init__(self) -> None:
        self.done = False
        self.rejected = 0  # messages dropped by the role's own checks (stale, duplicate, unexpected)
        self.notes: list[str] = []  # log lines for the shell to write (and clear)

    def answer(self, topic: str) -> list[Out]:
        """Replies to a query on ``queryable``."""
        return []

    def start(self, now: float) -> list[Out]:
        return []

    def on_message(self, topic: str, msg: Message, now: float) -> list[Out]:
        if msg.kind == "sync":
            return [Out("ctl/ready", "ready", {"role": self.name})]
        if msg.kind == "end":
            self.done = True
            return []
        return self.handle(topic, msg, now)

    def handle(self, topic: str, msg: Message, now: float) -> list[Out]:
        self.rejected += 1
        return []

    def on_peer(self, peer: str, alive: bool, now: float) -> list[Out]:
        return []

    def on_timer(self, now: float) -> list[Out]:
        return []

    def next_deadline(self) -> float | None:
        return None

    def stats(self) -> dict:
        return {"rejected": self.rejected}
