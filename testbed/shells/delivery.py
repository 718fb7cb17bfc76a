"""The delivery rules, written once: what reaches a role and what it is told, for both shells.

A shell moves the messages (``node.ZenohShell``: bytes over a session; ``inprocess``: objects
on a queue, in one process); a ``Delivery`` per role decides, the same way under both:

- **sender binding**: a message whose ``src`` does not own its topic (``protocol.sender_ok``,
  from ``TOPICS``) is rejected as ``wrong_src`` and never reaches the role (a credential of G5
  cannot speak for G6 even where an access control were loosened), so no role checks
  ``msg.src``;
- **peers' liveness**: ``peer(name, alive)`` tells the role of every other process's token
  (the Zenoh shell from the liveliness subscriber, the in-process shell at the start: every
  role of the phase is alive), never of its own;
- **warm-up**: ``warm_up`` before the shell's loop, so that first-use costs never fall inside
  a handler;
- **work**: a message's heavy pure computation (``Role.work``) runs before the message is
  delivered, in place with the role's ``pulse`` (the heartbeat goes on), unless the shell ran
  it already on its pool (``hand``: several roles' at once), and is handed back
  (``Role.take_work``); the result is the same either way;
- **rejections and floods**: counted by reason (``rejects``) and by topic (``refused_by_topic``),
  the first ``LOG_FIRST_REJECTS`` of each reason logged, then one line per 1000; a flood the
  shell's inbox dropped (``flood``) is counted as ``flood`` and told to the role
  (``Role.flooded``);
- **what the role said**: after every call the shell gets its output and takes its notes and
  its new events (``take_notes``, ``take_events``: recorded in the run directory as they are
  emitted, ``rundir.RoleEvents``).

The received counts (``received``, ``received_by_topic``) are what the telemetry reports.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.protocol import Out, Role, sender_ok
from fedgrid.testbed.contracts.rundir import RoleEvents
from fedgrid.testbed.contracts.wire import Message

LOG_FIRST_REJECTS = 20  # per reason; after that one line per 1000


def _quiet(line: str) -> None:
    pass


class Delivery:
    """The delivery rules for ``role``; ``events`` records its events (None: not recorded),
    ``warn`` logs a rejection (one line)."""

    def __init__(self, role: Role, events: RoleEvents | None = None, warn: Callable[[str], None] = _quiet):
        self.role = role
        self.events = events or RoleEvents(None, "", role.name)
        self.warn = warn
        self.rejects: Counter[str] = Counter()  # refused before the role, by reason
        self.refused_by_topic: Counter[str] = Counter()
        self.received = 0  # delivered to the role
        self.received_by_topic: Counter[str] = Counter()
        # whether the role ever has work to hand over (a stand-in that delegates may: asked every time)
        self._works = getattr(type(role), "work", None) is not Role.work
        self._handed: Message | None = None  # the message whose work the shell ran already

    # --- the role's life ----------------------------------------------------------------------

    def warm_up(self) -> None:
        self.role.warm_up()

    def start(self, now: float) -> list[Out]:
        return self.role.start(now)

    def timer(self, now: float) -> list[Out]:
        """``on_timer`` when the role's deadline has come, else nothing."""
        deadline = self.role.next_deadline()
        return self.role.on_timer(now) if deadline is not None and now >= deadline else []

    def peer(self, peer: str, alive: bool, now: float) -> list[Out]:
        """Another process's liveliness token appeared (``alive``) or went."""
        return [] if peer == self.role.name else self.role.on_peer(peer, alive, now)

    # --- messages -----------------------------------------------------------------------------

    def admits(self, topic: str, msg: Message) -> bool:
        """Whether ``msg`` may reach the role: its sender owns ``topic``."""
        return sender_ok(topic, msg.src)

    def job(self, topic: str, msg: Message) -> tuple | None:
        """The role's work on ``msg`` (``(function, args)``), for a shell that runs several at
        once; None if it has none or the message will not reach it."""
        return self.role.work(topic, msg) if self._works and self.admits(topic, msg) else None

    def hand(self, msg: Message, result) -> None:
        """The shell ran the role's work on ``msg``: its result."""
        self.role.take_work(msg, result)
        self._handed = msg

    def message(self, topic: str, msg: Message, now: float) -> list[Out]:
        """Deliver ``msg`` on ``topic``, its work done first; what the role answers."""
        if not self.admits(topic, msg):
            self.reject(topic, "wrong_src", f"{msg.src!r} does not send on {topic}")
            return []
        self.received += 1
        self.received_by_topic[topic] += 1
        if self._works:
            handed, self._handed = self._handed, None
            if handed is not msg and (job := self.role.work(topic, msg)) is not None:
                function, args = job
                self.role.take_work(msg, function(*args, self.role.pulse))
        return self.role.on_message(topic, msg, now)

    def reject(self, topic: str, reason: str, detail: str) -> None:
        """A message on ``topic`` refused before the role saw it (``reason``: ``wrong_src``,
        the decoder's, ``oversize``)."""
        self.rejects[reason] += 1
        self.refused_by_topic[topic] += 1
        n = self.rejects[reason]
        if n <= LOG_FIRST_REJECTS or n % 1000 == 0:
            self.warn(f"rejected message on {topic}: {reason} ({detail[:120]}, {n} so far)")

    def flood(self, topic: str, dropped: int, total: int, now: float) -> list[Out]:
        """The shell's inbox dropped ``dropped`` messages on ``topic`` (``total`` so far)."""
        self.rejects["flood"] += dropped
        self.refused_by_topic[topic] += dropped
        return self.role.flooded(topic, dropped, total, now)

    # --- what the role said -------------------------------------------------------------------

    def take_notes(self) -> list[str]:
        notes = self.role.notes
        if not notes:
            return []
        taken = list(notes)
        notes.clear()
        return taken

    def take_events(self) -> list[Event]:
        """The events the role emitted since the last call, recorded."""
        return self.events.take(self.role.events)
