"""The in-process shell: every role in one process, a FIFO message queue, a virtual clock.

Deterministic: messages are delivered in the order they were sent, to subscribers in role
order. The virtual clock only moves when nothing is in flight and a role waits on a
deadline (which a complete lockstep run never does). ``wire=True`` passes every message
through the msgpack encoder and decoder, as the Zenoh shell does (with the run's generators,
``gens``). A query (``get``) is answered at once by the role that serves it, and the
replies go to the asking role only. What reaches a role follows the delivery rules both
shells share (``shells.delivery``: sender binding, peers, warm-up, work); every role of the
phase is alive from the start. Role notes are collected in ``notes`` as ``(role, line)``,
their events recorded in the run directory as they are emitted (``events``: a
``rundir.RoleEvents`` per role name). With a ``pool`` (``shells.workers``), a message about
to reach several roles first has their ``work`` run on it at once, e.g. nine clients'
local training of a round; the results are the ones the roles would compute themselves,
bit for bit.
"""

from __future__ import annotations

from collections import deque

from fedgrid.agents.features import LocalData
from fedgrid.plant.model import GridModel
from fedgrid.testbed.contracts import wire as wire_format
from fedgrid.testbed.contracts.names import PLANT, Phase
from fedgrid.testbed.contracts.protocol import Out, Role, kinds_for_topic, topic_matches
from fedgrid.testbed.contracts.rundir import RoleEvents
from fedgrid.testbed.contracts.scenario import Scenario, grid_model
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.shells.delivery import Delivery
from fedgrid.testbed.shells.phase_roles import build_role, phase_roles

_new_tuple = tuple.__new__  # a Message without the NamedTuple constructor's extra call (the hot path)


class StalledError(RuntimeError):
    pass


class InProcessShell:
    def __init__(self, roles: list[Role], wire: bool = False, gens: tuple[str, ...] | None = None, pool=None,
                 events: dict[str, RoleEvents] | None = None):
        self.roles = roles
        self.deliveries = [Delivery(r, (events or {}).get(r.name)) for r in roles]
        self._of = {id(d.role): d for d in self.deliveries}
        self.pool = pool  # a multiprocessing pool for the roles' ``work``, or None
        self.wire = wire
        self.gens = gens
        self.now = 0.0
        self.queue: deque[tuple[str, Message, Delivery | None]] = deque()  # (topic, message, only this role)
        self.seq = 0
        self._subscribers: dict[str, tuple[Delivery, ...]] = {}
        self.notes: list[tuple[str, str]] = []

    def subscribers(self, topic: str) -> tuple[Delivery, ...]:
        """The delivery of every role subscribed to ``topic``, in role order."""
        found = self._subscribers.get(topic)
        if found is None:
            found = self._subscribers[topic] = tuple(d for d in self.deliveries
                                                     if any(topic_matches(p, topic) for p in d.role.subscriptions))
        return found

    def send(self, role: Role, outs: list[Out]) -> None:
        """Queue what ``role`` returned; take its notes and events."""
        asker = self._of[id(role)]
        append, src = self.queue.append, role.name
        for o in outs:
            if o.kind == "get":
                for server in self.deliveries:
                    if server.role.queryable == o.topic:
                        for reply in server.role.answer(o.topic):
                            append((o.topic, self._message(server.role.name, reply), asker))
                        self._take(server)
            elif self.wire:
                append((o.topic, self._message(src, o), None))
            else:
                self.seq += 1
                append((o.topic, _new_tuple(Message, (o.kind, src, self.seq, o.step, o.t, o.body)), None))
        self._take(asker)

    def _message(self, src: str, o: Out) -> Message:
        self.seq += 1
        if self.wire:
            payload = wire_format.encode(o.kind, src, self.seq, o.step, o.t, o.body)
            return wire_format.decode(payload, kinds_for_topic(o.topic), self.gens)
        return Message(o.kind, src, self.seq, o.step, o.t, o.body)

    def _take(self, d: Delivery) -> None:
        if d.role.notes:
            self.notes += [(d.role.name, line) for line in d.take_notes()]
        d.take_events()

    def _work_ahead(self, topic: str, msg: Message, subs: tuple[Delivery, ...]) -> None:
        """The ``work`` of the roles a message is about to reach, on the pool at once (when
        there is more than one)."""
        jobs = [(d, job) for d in subs if (job := d.job(topic, msg)) is not None]
        if len(jobs) > 1:
            for (d, _), result in zip(jobs, self.pool.starmap(call, [job for _, job in jobs])):
                d.hand(msg, result)

    def run(self, main: Role) -> None:
        """Run until ``main`` is done."""
        for d in self.deliveries:
            d.warm_up()
        for d in self.deliveries:
            for peer in self.deliveries:
                self.send(d.role, d.peer(peer.role.name, True, self.now))
        for d in self.deliveries:
            self.send(d.role, d.start(self.now))
        queue, send, subscribers, pool = self.queue, self.send, self.subscribers, self.pool
        while True:
            now = self.now
            while queue:
                topic, msg, only = queue.popleft()
                if only is not None:
                    send(only.role, only.message(topic, msg, now))
                    continue
                subs = subscribers(topic)
                if pool is not None and len(subs) > 1:
                    self._work_ahead(topic, msg, subs)
                for d in subs:
                    outs = d.message(topic, msg, now)
                    if outs or d.role.notes:
                        send(d.role, outs)
            if main.done:
                for d in self.deliveries:
                    self._take(d)
                return
            deadlines = [t for d in self.deliveries if (t := d.role.next_deadline()) is not None]
            if not deadlines:
                raise StalledError("nothing in flight and no role waits on a deadline")
            self.now = max(self.now, min(deadlines))
            for d in self.deliveries:
                outs = d.timer(self.now)
                send(d.role, outs)


def call(function, args):
    """``function(*args)``: a role's ``work`` on a pool worker."""
    return function(*args)


def run_phase(scenario: Scenario, phase: str = Phase.EXECUTE, model: GridModel | None = None, wire: bool = False,
              workdir=None, pool=None, data: dict[str, LocalData] | None = None,
              training_run: int = 0) -> tuple[dict[str, Role], InProcessShell]:
    """All roles of one phase of ``scenario`` in one process (their ``work`` on ``pool``, if
    given), their events recorded in ``workdir`` as they are emitted: the roles by name, and
    the shell (its ``notes``). ``data``: the train phase's
    recordings by generator, handed over in memory (else read from ``workdir``).
    ``training_run``: which training run a collect phase runs (0-based)."""
    model = model or grid_model(scenario)
    data = data or {}
    names = phase_roles(phase, scenario)
    roles = [build_role(name, scenario, model, phase=phase, workdir=workdir, data=data, training_run=training_run)
             for name in names]
    events = {name: RoleEvents(workdir, phase, name) for name in names} if workdir is not None else None
    shell = InProcessShell(roles, wire=wire, gens=scenario.generators, pool=pool, events=events)
    shell.run(roles[0])
    return {r.name: r for r in roles}, shell


def run_in_process(scenario: Scenario, model: GridModel | None = None, wire: bool = False, workdir=None):
    """The execution of ``scenario`` in one process; returns the plant role (trajectory,
    events). A scenario that deploys a model finds it in ``workdir/model.npz``."""
    return run_phase(scenario, Phase.EXECUTE, model, wire, workdir)[0][PLANT]
