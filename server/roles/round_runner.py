"""The aggregator of the train phase: the federated rounds (sans-IO).

It runs ``FederatedRounds`` for the scenario's federation settings. It broadcasts the
global model of the open round on ``fl/global``, takes updates on ``fl/update/<Gi>`` (the
delivery binds the sender to that agent, the role that the body names the same client;
the rest of the checks are ``FederatedRounds.offer``'s), closes the round when every client reported or at the round
timeout (with at least ``min_participants``; otherwise the round stays open, the model is
broadcast again and the timeout restarts), and after the last round broadcasts the final
model with ``done = 1`` and leaves. The run directory gets ``fl_rounds.jsonl`` and
``checkpoint.npz`` after every round, and ``model.npz`` at the end (``rundir.RoundFiles``,
``rundir.write_model``). ``resume=True``
continues from the checkpoint there; without it an existing checkpoint is an error, so
that no run silently continues another one.

Absent clients (``attendance``): a round waits only for the clients that can answer it. A client is present
while its liveliness token is (``on_peer``); one that has not yet joined is waited for until
``runtime.start_timeout_s`` after the aggregator started; one that did not answer a round
within ``round_timeout_s`` is unresponsive and not waited for again until it answers. A
round closes as soon as every client it waits for has answered (still with at least
``min_participants`` updates). A client that comes back (liveliness, or an update) is
waited for again from the open round, which it fetches (``get fl/model``). Each change is an
event (``client_lost``, ``client_back``) in ``events``.

Emulated links (``testbed.contracts.netem``): every broadcast of a round is an attempt (its number
travels as the envelope's ``step``); the fate of the model on ``aggregator->Gi`` and of
the answer on ``Gi->aggregator`` is a hash of round and attempt, so the aggregator knows
which clients can answer and closes the round as soon as they all have (with at least
``min_participants``), without waiting for the timeout; an update lost on its link is
dropped and counted. Only the timeout itself (too few can answer) costs wall time.

It answers ``get fl/model`` with the open round's model. The execute phase's aggregator is
``ModelServer`` (``model_server``), which serves the trained one.

Per-client models (a strategy whose ``aggregate_models`` returns them: clustered, FedPer,
Ditto): every ``fl_global`` (broadcast and reply) carries, beside the global ``params``, the
distinct per-client models ``models`` and ``assign`` {client: index}; each client trains
from, and each agent runs, its own entry. ``checkpoint.npz`` and ``model.npz`` hold them too.
"""

from __future__ import annotations

from pathlib import Path

from fedgrid.agents.policy import ModelSpec, initial_params
from fedgrid.plant.network import load_case
from fedgrid.server.roles.attendance import Attendance
from fedgrid.server.roles.model_server import model_body
from fedgrid.server.rounds import FederatedRounds
from fedgrid.server.strategies import ClientUpdate, Context, make_strategy
from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.names import AGGREGATOR, Phase, gen_of
from fedgrid.testbed.contracts.netem import Links
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.rundir import RoundFiles, write_model
from fedgrid.testbed.contracts.scenario import Scenario


class RoundRunner(Role):
    name = AGGREGATOR
    subscriptions = ("ctl/sync", "ctl/end", "fl/update/*")
    queryable = "fl/model"

    def __init__(self, scenario: Scenario, workdir: Path | None = None, resume: bool = False):
        super().__init__()
        if scenario.training is None or scenario.federation is None:
            raise ValueError(f"{scenario.name} has no training and federation sections to train with")
        fed = scenario.federation
        self.workdir = Path(workdir or ".")
        self.spec = ModelSpec.from_training(scenario.training)
        self.deadline: float | None = None
        self.waits = 0
        self.resent = 0
        self.resent_in_round = 0  # duplicates ignored since the last round closed (logged with it)
        self.started = self.opened = 0.0
        self.train_wall_s: float | None = None  # from the first broadcast to the final model
        self.attempt = 0  # broadcasts of the open round so far, minus one
        self.reachable: set[str] = set()  # clients whose model and answer get through this attempt
        self.lost_in_round: set[str] = set()
        self.partial_rounds = 0
        self.links = Links(scenario.network, scenario.seed)
        case = load_case(scenario.case)  # the inertia constants of the scenario's case
        inertia = {g: float(h) for g, h in zip(case.gen_names, case.inertia_s)}
        self.strategy = make_strategy(fed.strategy, Context(fed.clients, inertia, case), fed.strategy_params)
        files = RoundFiles(self.workdir)
        if not resume and files.checkpoint_file.exists():
            raise ValueError(f"{files.checkpoint_file} exists: pass --resume to continue it")
        self.rounds = FederatedRounds.resume(self.strategy, initial_params(self.spec, scenario.seed), list(fed.clients),
                                             fed.rounds, fed.min_participants, files)
        self.timeout = fed.round_timeout_s
        self.attendance = Attendance(list(fed.clients), scenario.runtime.start_timeout_s)
        if self.rounds.completed:
            self.notes.append(f"resumed from the checkpoint after round {self.rounds.completed} "
                              f"of {fed.rounds}: round {self.rounds.current} is open")

    # --- what is served -----------------------------------------------------------------------

    def _global(self) -> Out:
        r = self.rounds
        return Out("fl/global", "fl_global", model_body(min(r.current, r.rounds), r.models, int(r.done)),
                   step=self.attempt)

    def answer(self, topic: str) -> list[Out]:
        """The reply to ``get fl/model``: the open round's global model."""
        return [self._global()._replace(topic=topic)]

    # --- training -----------------------------------------------------------------------------

    def start(self, now):
        self.opened = self.started = now
        if self.rounds.done:
            return self._finish()
        self.attendance.open_window(now)
        return self._broadcast(now)

    # --- who is waited for ----------------------------------------------------------------------

    def waited_for(self, now: float) -> set[str]:
        """The clients the open round waits for: reachable this attempt, and waited for by
        ``attendance``."""
        return self.attendance.waited_for(self.reachable, now)

    def _event(self, kind: str, client: str, what: str) -> None:
        self.events.append(Event(None, None, kind, what, client=client, round=self.rounds.current,
                                 phase=Phase.TRAIN))
        self.notes.append(what)

    def _lost(self, client: str, why: str) -> None:
        self.attendance.lost(client)
        self._event("client_lost", client, f"{client} {why}: round {self.rounds.current} and later do not wait for it")

    def _back(self, client: str, why: str) -> None:
        if self.attendance.back(client):
            self._event("client_back", client, f"{client} {why}: waited for again from round {self.rounds.current}")

    def on_peer(self, peer, alive, now):
        client = gen_of(peer)
        r, who = self.rounds, self.attendance
        if r.done or client not in r.expected:
            return []
        if alive:
            who.present.add(client)
            who.joined.add(client)
            if client not in who.unresponsive:
                self._back(client, "is back (liveliness)")
            return []
        if client in who.present:
            who.present.discard(client)
            self._lost(client, "is gone (liveliness)")
        return self._maybe_close(now)

    def _maybe_close(self, now) -> list[Out]:
        """Close the open round if everyone it waits for has answered (and enough did)."""
        r = self.rounds
        if r.done or self.deadline is None:
            return []
        enough = len(r.updates) >= r.min_participants
        return self._close(now) if r.complete() or (enough and self.waited_for(now) <= r.updates.keys()) else []

    def _broadcast(self, now) -> list[Out]:
        """The open round's model, as attempt ``self.attempt``; which clients can answer it."""
        r = self.rounds
        links, rnd, a = self.links, r.current, self.attempt
        self.reachable = {c for c in r.expected if links.peek(AGGREGATOR, c, "fl_global", a, None, rnd)
                          and links.peek(c, AGGREGATOR, "fl_update", a, None, rnd)}
        self.deadline = now + self.timeout
        return [self._global()]

    def handle(self, topic, msg, now):
        if msg.kind != "fl_update" or topic != f"fl/update/{msg.body['gen']}":  # its sender is that agent (the shell)
            self.rejected += 1
            return []
        b = msg.body
        gen, rnd = b["gen"], b["round"]
        if gen in self.attendance.unresponsive:  # it answers again (whatever the round): wait for it again
            self.attendance.unresponsive.discard(gen)
            self._back(gen, "answers again")
        copies = self.links.fate(gen, AGGREGATOR, "fl_update", msg.step, None, rnd)
        if not copies:
            self.lost_in_round.add(gen)
            return []  # lost on its emulated link (counted in the ledger)
        out = []
        for _ in copies:
            out += self._on_update(gen, rnd, b, now)
        return out

    def _on_update(self, gen: str, rnd: int, b: dict, now) -> list[Out]:
        r = self.rounds
        if r.done:
            self.rejected += 1
            return []
        if (rnd == r.current and gen in r.updates) or (rnd <= len(r.history) and gen in r.history[rnd - 1].participants):
            self.resent += 1  # agents re-send when they see a round's model again: already counted
            self.resent_in_round += 1
            return []
        reason = r.offer(ClientUpdate(gen, rnd, b["params"], b["n_samples"], b["loss"], b.get("personal")))
        if reason is not None:
            self.rejected += 1
            self.notes.append(f"rejected the update of {gen} for round {rnd}: {reason}")
            return []
        return self._maybe_close(now)

    def on_timer(self, now):
        if self.deadline is None:
            return []
        who = self.attendance
        if who.join_deadline is not None and now >= who.join_deadline:
            for c in who.close_window():  # who has not joined by now is absent
                self._lost(c, f"has not joined within {who.join_timeout_s:g} s")
            if now < self.deadline:
                return self._maybe_close(now)
        if now < self.deadline:
            return []
        r = self.rounds
        for c in sorted(self.waited_for(now) - r.updates.keys()):
            who.unresponsive.add(c)
            self._lost(c, f"did not answer round {r.current} within {self.timeout:g} s")
        if len(r.updates) >= r.min_participants:
            missing = sorted(set(r.expected) - set(r.updates))
            self.notes.append(f"round {r.current} closes at its timeout without {', '.join(missing)}")
            return self._close(now)
        self.waits += 1
        self.notes.append(f"round {r.current}: {len(r.updates)} of at least {r.min_participants} updates after "
                        f"{self.timeout:g} s; waiting again")
        self.attempt += 1
        return self._broadcast(now)

    def _close(self, now) -> list[Out]:
        record = self.rounds.close()
        if record is None:
            return []
        dup = f", {self.resent_in_round} re-sent duplicates ignored" if self.resent_in_round else ""
        missing = sorted(set(self.rounds.expected) - set(record.participants))
        if missing:
            self.partial_rounds += 1
            lost = sorted(set(missing) & (self.lost_in_round | (set(self.rounds.expected) - self.reachable)))
            dup += f", without {', '.join(missing)}" + (f" ({', '.join(lost)} lost on emulated links)" if lost else "")
        self.notes.append(f"round {record.round}: {len(record.participants)} updates, mean local loss "
                          f"{record.mean_local_loss:.3e}, checkpoint written ({now - self.opened:.2f} s){dup}")
        self.opened, self.resent_in_round, self.attempt, self.lost_in_round = now, 0, 0, set()
        if self.rounds.done:
            return self._finish(now)
        return self._broadcast(now)

    def _finish(self, now: float | None = None) -> list[Out]:
        r = self.rounds
        if now is not None:
            self.train_wall_s = now - self.started
        write_model(self.workdir, self.spec, r.global_params, {"rounds": r.completed, "strategy": self.strategy.name},
                    r.models)
        self.deadline = None
        self.done = True
        return [self._global()]

    def next_deadline(self):
        if self.deadline is not None and self.attendance.window_open_for_some():
            return min(self.deadline, self.attendance.join_deadline)
        return self.deadline

    def stats(self) -> dict:
        r = self.rounds
        out = {"phase": Phase.TRAIN, "rejected": self.rejected, "waits": self.waits, "resent": self.resent,
               "partial_rounds": self.partial_rounds, "absent": len(self.attendance.absent), **self.links.stats()}
        out.update(round=r.completed, rounds=r.rounds, strategy=self.strategy.name, updates_in=len(r.updates), train_wall_s=self.train_wall_s,
                   last_loss=r.history[-1].mean_local_loss if r.history else None)
        if r.models.per_client:
            out["models"] = len(r.models.models)  # the distinct per-client (or per-group) models
        if r.history:
            last = r.history[-1]
            out["participants"] = len(last.participants)
            out.update({f"weight:{g}": w for g, w in last.weights.items()})
            out["excluded"] = ", ".join(last.excluded)  # the clients the strategy left out (robust rules)
        return out
