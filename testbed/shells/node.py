"""The Zenoh shell: one OS process runs one role over a Zenoh session.

``python -m fedgrid.testbed.shells.node ROLE --run-id ID --connect ENDPOINT --scenario FILE --out DIR
[--phase collect|train|execute] [--training-run K] [--resume] [--credential-fd N | --credentials FILE] [--tls-ca ...]``
(``testbed node`` is the same). The process signs in as its role with the credential it was
handed (an inherited pipe from ``testbed up``, or a 0600 file for a role on another host).
Receive path: subscriber callbacks put raw samples on the inbox (``inbox.FairInbox``: one
bounded lane per topic, drained in turn, so that a sender flooding its own topic is dropped
and named, ``role.flooded``, and the others are served as before; a sample larger than its
topic's kinds may be, ``wire.MAX_BYTES``, is refused there, before it is copied); the main
thread decodes and validates each one (a bad one is dropped, counted by reason, and logged)
and hands it to the role through the delivery rules both shells share (``shells.delivery``:
sender binding, peers, work, floods); what the role returns is encoded and published.
Queries (``get``) and their replies, and queries to a role's queryable, go through the same
queue. Control-loop topics use congestion
control BLOCK, telemetry and events DROP. Every put and query on a key the router caps waits,
if it must, until ``PACE_FACTOR`` / ``max_hz`` has passed since the last one there
(``shells.pacing``: the router drops only what a liar sends). Every wait has a deadline. The telemetry (every 0.5 s, with
``pid`` and ``beat``, a counter) is the heartbeat the orchestrator supervises: sent by the
main loop, and from within a long handler through ``role.pulse`` (an FL client's local
training beats after every mini-batch), so it stops exactly when the main thread stops
making progress. SIGUSR1 / SIGUSR2 inject a deadlock / a busy loop (``procutil``; sent before
the handlers are installed, in the first moments of the process, they kill it instead). The
role's events are recorded as they are emitted and published on ``events/<role>``; at the
end its ``outputs()`` go to the run directory (``rundir.write_role_outputs``, as under
``testbed run``): the plant's ``trajectory.npz`` and ``plant_result.json`` (under
``training/`` in the collect phase), a recording agent's ``training/data/<Gi>.npz``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
import traceback
from pathlib import Path

from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.access import AccessError, Credential, load_credential, read_credential_fd
from fedgrid.testbed.contracts.names import PHASES, Phase
from fedgrid.testbed.contracts.protocol import Out, Role, kinds_for_topic
from fedgrid.testbed.contracts.rundir import RoleEvents, write_role_outputs
from fedgrid.testbed.contracts.scenario import ScenarioError, grid_model, load_scenario
from fedgrid.testbed.shells.bus import Tls, add_tls_arguments, key, open_client, tls_from
from fedgrid.testbed.shells.delivery import Delivery
from fedgrid.testbed.shells.inbox import QUERIES, FairInbox, RateGate
from fedgrid.testbed.shells.pacing import Pacer
from fedgrid.testbed.shells.phase_roles import build_role
from fedgrid.testbed.shells.procutil import Stop, die_with_parent, install_hang_injection, raise_on_signals

TELEMETRY_PERIOD_S = 0.5
QUERY_TIMEOUT_MS = 2000
QUERY = "?"  # inbox marker of a query to the role's queryable


class ZenohShell:
    def __init__(self, role: Role, run_id: str, endpoint: str, log: logging.Logger,
                 gens: tuple[str, ...] | None = None, credential: Credential | None = None, tls: Tls | None = None,
                 events: RoleEvents | None = None):
        self.role = role
        self.delivery = Delivery(role, events, lambda line: log.warning("%s", line))
        self.credential, self.tls = credential, tls
        self.gens = gens  # the run's generators: what the decoder checks arrays and names against
        self.run_id = run_id
        self.endpoint = endpoint
        self.log = log
        self.prefix = key(run_id, "")
        self.inbox = FairInbox()
        self.gate = RateGate(self.prefix)  # each key held to its cap here too, however many sessions a liar opens
        self.pacer = Pacer()  # the send clock of every capped key (protocol.pace_interval)
        self.events_topic = f"events/{role.name}"
        self._caps: dict[str, int] = {}  # per key: the largest payload its topic's kinds may be (wire.max_bytes)
        self.handler_errors = 0
        self.sent = 0
        self.seq = 0
        self._publishers: dict[str, object] = {}
        self.started_wall: float | None = None  # when the role began stepping (plant), wall clock
        self._kinds: dict[str, frozenset[str]] = {}
        self.session = None
        self.beats = 0  # telemetry messages sent: the heartbeat the orchestrator's watchdog counts
        self.next_telemetry = 0.0  # monotonic s
        role.pulse = self.pulse  # a long computation inside a handler (local training) keeps beating

    # --- I/O ------------------------------------------------------------------------------------

    def _publisher(self, topic: str):
        import zenoh

        pub = self._publishers.get(topic)
        if pub is None:
            cc = (zenoh.CongestionControl.DROP if topic.startswith(("telemetry/", "events/"))
                  else zenoh.CongestionControl.BLOCK)
            # express=True (no batching) measured slower here: 308-325 vs 347-369 steps/s
            pub = self.session.declare_publisher(key(self.run_id, topic), congestion_control=cc,
                                                 allowed_destination=zenoh.Locality.REMOTE)
            self._publishers[topic] = pub
        return pub

    def _encode(self, o) -> bytes:
        self.seq += 1
        return wire.encode(o.kind, self.role.name, self.seq, o.step, o.t, o.body)

    def send(self, outs) -> None:
        for o in outs:
            if o.kind == "get":  # replies come back through the inbox, as messages on o.topic
                self.pacer.wait(o.topic, "query")
                self.session.get(key(self.run_id, o.topic), handler=self._on_reply, timeout=QUERY_TIMEOUT_MS)
                continue
            self.pacer.wait(o.topic)
            self._publisher(o.topic).put(self._encode(o))
            self.sent += 1
        for line in self.delivery.take_notes():
            self.log.info("%s", line)
        for ev in self.delivery.take_events():
            self.pacer.wait(self.events_topic)
            self._publisher(self.events_topic).put(self._encode(Out(self.events_topic, "event",
                                                                    {"kind": ev.kind, "what": ev.what[:400]}, ev.step, ev.t)))

    def _on_sample(self, sample) -> None:
        key_expr = str(sample.key_expr)
        payload = sample.payload
        cap = self._caps.get(key_expr)
        if cap is None:
            cap = self._caps[key_expr] = wire.max_bytes(kinds_for_topic(key_expr.removeprefix(self.prefix)))
        if not self.gate.allow(key_expr, time.monotonic()):  # beyond the key's cap: dropped unread, counted
            self.inbox.refuse(key_expr)
        elif len(payload) > cap:  # refused by size before it is copied: counted by the main loop
            self.inbox.put(key_expr, (key_expr, None))
        elif not self.inbox.full(key_expr):
            self.inbox.put(key_expr, (key_expr, payload.to_bytes()))

    def _on_reply(self, reply) -> None:
        if reply.ok is not None:
            self._on_sample(reply.ok)

    def _on_query(self, query) -> None:
        self.inbox.put(QUERIES, (QUERY, query))

    def _answer(self, query) -> None:
        try:
            for o in self.role.answer(self.role.queryable):
                query.reply(key(self.run_id, self.role.queryable), self._encode(o))
        finally:
            query.drop()

    def _on_liveliness(self, sample) -> None:
        import zenoh

        peer_key, alive = str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT
        self.inbox.put_peer(peer_key, alive, (None, (peer_key, alive)))

    # --- the loop ---------------------------------------------------------------------------------

    def run(self) -> None:
        self.session = open_client(self.endpoint, self.credential, self.tls)
        try:
            # Plain callbacks (zenoh-python runs them on its own Python thread): measured faster
            # here than Callback(..., indirect=False) on the network thread (720 vs 590 steps/s).
            subs = [self.session.declare_subscriber(key(self.run_id, pattern), self._on_sample)
                    for pattern in self.role.subscriptions]
            live = self.session.liveliness().declare_subscriber(key(self.run_id, "alive/**"), self._on_liveliness,
                                                                history=True)
            queryable = (self.session.declare_queryable(key(self.run_id, self.role.queryable), self._on_query)
                         if self.role.queryable else None)
            token = self.session.liveliness().declare_token(key(self.run_id, f"alive/{self.role.name}"))
            self.pulse()  # the first heartbeat: from here on the watchdog's silence bound applies
            self.log.info("%s up: connected to %s, run %s", self.role.name, self.endpoint, self.run_id)
            self._loop()
            self.send_telemetry()
            time.sleep(0.1)  # let the last publications leave
            del token, live, subs, queryable
        finally:
            self.session.close()

    def _loop(self) -> None:
        role, delivery = self.role, self.delivery
        self.send(delivery.start(time.monotonic()))
        alive_prefix = self.prefix + "alive/"
        while not role.done:
            now = time.monotonic()
            deadline = role.next_deadline()
            wake = min(self.next_telemetry, deadline) if deadline is not None else self.next_telemetry
            item = self.inbox.get(max(0.0, wake - now))
            now = time.monotonic()
            if item is not None:
                key_expr, data = item
                try:
                    if key_expr is QUERY:
                        self._answer(data)
                    elif key_expr is None:
                        peer_key, alive = data
                        if peer_key.startswith(alive_prefix):
                            peer = peer_key[len(alive_prefix):]
                            if peer != role.name:
                                self.log.info("peer %s %s", peer, "alive" if alive else "gone")
                            self.send(delivery.peer(peer, alive, now))
                    else:
                        self._deliver(key_expr, data, now)
                except Stop:
                    raise
                except Exception:  # a bug in a role must not kill the process: count and log it
                    self.handler_errors += 1
                    self.log.error("handler error:\n%s", traceback.format_exc())
            floods = self.inbox.floods()
            if floods:
                self._flooded(floods, now)
            self.send(delivery.timer(now))
            if self.started_wall is None and role.stepping:
                self.started_wall = time.time()
                self.log.info("started stepping")
            self.pulse(now)

    def _flooded(self, floods: dict[str, int], now: float) -> None:
        for key_expr, n in floods.items():
            topic = f"queries to {self.role.queryable}" if key_expr == QUERIES else key_expr.removeprefix(self.prefix)
            self.send(self.delivery.flood(topic, n, self.inbox.dropped[key_expr], now))

    def pulse(self, now: float | None = None) -> None:
        """Send the telemetry (the heartbeat) if it is due: from the loop, and from within a
        long handler through ``role.pulse``."""
        now = time.monotonic() if now is None else now
        if now >= self.next_telemetry:
            self.send_telemetry()
            self.next_telemetry = now + TELEMETRY_PERIOD_S

    def _deliver(self, key_expr: str, data: bytes, now: float) -> None:
        topic = key_expr.removeprefix(self.prefix)
        kinds = self._kinds.get(topic)
        if kinds is None:
            kinds = self._kinds[topic] = kinds_for_topic(topic)
        if data is None:
            self.delivery.reject(topic, "oversize", f"more than {wire.max_bytes(kinds)} bytes, refused unread")
            return
        try:
            msg = wire.decode(data, kinds, self.gens)
        except wire.DecodeError as exc:
            self.delivery.reject(topic, exc.reason, str(exc))
            return
        self.send(self.delivery.message(topic, msg, now))

    def send_telemetry(self) -> None:
        self.beats += 1
        stats = {k: v for k, v in self.role.stats().items() if isinstance(v, (int, float, str, bool))}
        d = self.delivery
        stats.update({"pid": os.getpid(), "beat": self.beats, "received": d.received, "sent": self.sent,
                      "handler_errors": self.handler_errors, "rejected_wire": sum(d.rejects.values()), "wall_time": time.time(),
                      "started_wall": self.started_wall, "paced": self.pacer.waited, "paced_s": self.pacer.waited_s})
        stats.update({f"rejected_{r}": n for r, n in d.rejects.items()})
        stats.update({f"recv:{t}": n for t, n in d.received_by_topic.items()})
        stats.update({f"malformed:{t}": n for t, n in d.refused_by_topic.items()})
        self.send([_telemetry(self.role.name, stats)])


def _telemetry(name: str, stats: dict):
    return Out(f"telemetry/{name}", "telemetry", {"role": name, "stats": stats})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="testbed node", description="run one role of a testbed over Zenoh")
    p.add_argument("role", help="plant | center | aggregator | agent/<Gi> (a generator with an agent: "
                                "agent/G2 ... agent/G10 on IEEE 39)")
    p.add_argument("--run-id", required=True)
    p.add_argument("--connect", required=True, help="Zenoh endpoint of the router, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--scenario", required=True, help="the (resolved) scenario file")
    p.add_argument("--out", help="run directory (outputs, training data, FL checkpoints)")
    p.add_argument("--clock", choices=["lockstep", "realtime"])
    p.add_argument("--phase", choices=list(PHASES), default=Phase.EXECUTE)
    p.add_argument("--resume", action="store_true", help="aggregator: continue from the checkpoint in --out")
    p.add_argument("--training-run", type=int, default=0,
                   help="collect: which training run of training.faults (0-based; default the first)")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--credentials", help="this role's credential file (0600; from testbed router-config)")
    who.add_argument("--credential-fd", type=int, help=argparse.SUPPRESS)  # an inherited pipe (testbed up)
    add_tls_arguments(p)
    args = p.parse_args(argv)
    die_with_parent()
    raise_on_signals()
    install_hang_injection()
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {args.role} %(levelname)s %(message)s", stream=sys.stdout)
    log = logging.getLogger("fedgrid")
    try:  # a signal may land anywhere, the start-up included: always the same clean exit
        return _run(args, log)
    except Stop as stop:
        log.info("stopped by %s", stop)
        return stop.exit_code


def _run(args, log: logging.Logger) -> int:
    out = Path(args.out) if args.out else None
    try:
        credential = (read_credential_fd(args.credential_fd) if args.credential_fd is not None else
                      load_credential(Path(args.credentials)) if args.credentials else None)
        tls = tls_from(args)
    except (AccessError, ValueError) as exc:
        log.error("%s", exc)
        return 2
    if credential is not None and (credential.user != args.role or credential.run_id != args.run_id):
        log.error("the credential is %s's of run %s, not %s's of run %s", credential.user, credential.run_id,
                  args.role, args.run_id)
        return 2
    try:
        scenario = load_scenario(args.scenario)
        role = build_role(args.role, scenario, grid_model(scenario), clock=args.clock, phase=args.phase,
                          workdir=out, resume=args.resume, training_run=args.training_run)
    except (ScenarioError, ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    shell = ZenohShell(role, args.run_id, args.connect, log, scenario.generators, credential, tls,
                       RoleEvents(out, args.phase, args.role, resume=args.resume))
    shell.delivery.warm_up()  # before the loop: its first-use costs must not silence the heartbeat
    try:
        shell.run()
    except Stop:
        raise
    except Exception as exc:  # zenoh's own error: no router there, or the router refused this credential
        if shell.session is not None:
            raise
        log.error("cannot connect to the router at %s as %s: %s", args.connect, credential.user if credential else
                  "an anonymous client", str(exc).split(" at ")[0])
        return 2
    data = (write_role_outputs(out, args.phase, role.name, role.outputs(), shell.started_wall, shell.delivery.rejects)
            if out else None)
    if data is not None:
        log.info("recorded %d samples", len(data))
    if role.failure:
        log.error("run failed: %s", role.failure)
        return 3
    log.info("%s done (%s)", role.name, json.dumps(role.stats()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
