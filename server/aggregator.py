"""The FL aggregator role (sans-IO).

Training (``phase="train"``): runs ``FederatedRounds`` for the scenario's federation
settings. It broadcasts the global model of the open round on ``fl/global``, takes updates
on ``fl/update/<Gi>`` (the sender must be that agent; the rest of the checks are
``FederatedRounds.offer``'s), closes the round when every client reported or at the round
timeout (with at least ``min_participants``; otherwise the round stays open, the model is
broadcast again and the timeout restarts), and after the last round broadcasts the final
model with ``done = 1`` and leaves. The working directory gets ``fl_rounds.jsonl``,
``checkpoint.npz`` after every round, and ``model.npz`` at the end. ``resume=True``
continues from the checkpoint there; without it an existing checkpoint is an error, so
that no run silently continues another one.

Execution (``phase="execute"``): serves the trained model (``model.npz``) to agents that
(re)join. Both phases answer ``get fl/model`` with the current global model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.policy import ModelSpec, initial_params, load_model, save_model
from plant.network import load_ieee39
from server.rounds import FederatedRounds
from server.strategies import ClientUpdate, make_strategy
from testbed.protocol import Out, Role
from testbed.scenario import Scenario


class AggregatorRole(Role):
    name = "aggregator"
    subscriptions = ("ctl/sync", "ctl/end", "fl/update/*")
    queryable = "fl/model"

    def __init__(self, scenario: Scenario | None = None, phase: str = "execute", workdir: Path | None = None,
                 resume: bool = False):
        super().__init__()
        self.phase = phase
        self.rounds: FederatedRounds | None = None
        self.params: dict[str, np.ndarray] | None = None  # the model served in execution
        self.served_round = 0
        self.deadline: float | None = None
        self.waits = 0
        self.resent = 0
        self.resent_in_round = 0  # duplicates ignored since the last round closed (logged with it)
        self.started = self.opened = 0.0
        self.train_wall_s: float | None = None  # from the first broadcast to the final model
        if scenario is None or scenario.training is None:
            return
        self.workdir = Path(workdir or ".")
        self.spec = ModelSpec.from_training(scenario.training)
        if phase == "train":
            fed = scenario.federation
            case = load_ieee39()
            inertia = {g: float(h) for g, h in zip(case.gen_names, case.inertia_s)}
            strategy = make_strategy(fed.strategy, {g: inertia[g] for g in fed.clients})
            if not resume and (self.workdir / "checkpoint.npz").exists():
                raise ValueError(f"{self.workdir / 'checkpoint.npz'} exists: pass --resume to continue it")
            self.rounds = FederatedRounds.resume(strategy, initial_params(self.spec, scenario.seed), list(fed.clients),
                                                 fed.rounds, fed.min_participants, self.workdir)
            self.timeout = fed.round_timeout_s
            self.strategy = fed.strategy
            if self.rounds.completed:
                self.notes.append(f"resumed from the checkpoint after round {self.rounds.completed} "
                                  f"of {fed.rounds}: round {self.rounds.current} is open")
        elif (self.workdir / "model.npz").exists():
            spec, self.params, meta = load_model(self.workdir / "model.npz")
            if spec != self.spec:
                raise ValueError(f"{self.workdir / 'model.npz'} was trained for {spec}, the scenario wants {self.spec}")
            self.served_round = int(meta.get("rounds", 0))
        else:
            self.notes.append(f"no trained model in {self.workdir / 'model.npz'}: agents that need one will not get "
                              "ready (train it first: testbed up/run without --remote, or --retrain)")

    # --- what is served -----------------------------------------------------------------------

    def _global(self) -> Out:
        if self.rounds is not None:
            r = self.rounds
            return Out("fl/global", "fl_global", {"round": min(r.current, r.rounds), "params": r.global_params,
                                                   "done": int(r.done)})
        return Out("fl/global", "fl_global", {"round": self.served_round, "params": self.params, "done": 1})

    def answer(self, topic: str) -> list[Out]:
        """The reply to ``get fl/model``: the current global model (none before there is one)."""
        if self.rounds is None and self.params is None:
            return []
        return [self._global()._replace(topic=topic)]

    # --- training -----------------------------------------------------------------------------

    def start(self, now):
        self.opened = self.started = now
        if self.rounds is None:
            return []
        if self.rounds.done:
            return self._finish()
        self.deadline = now + self.timeout
        return [self._global()]

    def handle(self, topic, msg, now):
        r = self.rounds
        if r is None or msg.kind != "fl_update" or topic != f"fl/update/{msg.body['gen']}" \
                or msg.src != f"agent/{msg.body['gen']}":
            self.rejected += 1
            return []
        b = msg.body
        gen, rnd = b["gen"], b["round"]
        if (rnd == r.current and gen in r.updates) or (rnd <= len(r.history) and gen in r.history[rnd - 1].participants):
            self.resent += 1  # agents re-send when they see a round's model again: already counted
            self.resent_in_round += 1
            return []
        reason = r.offer(ClientUpdate(gen, rnd, b["params"], b["n_samples"], b["loss"]))
        if reason is not None:
            self.rejected += 1
            self.notes.append(f"rejected the update of {gen} for round {rnd}: {reason}")
            return []
        return self._close(now) if r.complete() else []

    def on_timer(self, now):
        if self.deadline is None or now < self.deadline or self.rounds is None:
            return []
        r = self.rounds
        if len(r.updates) >= r.min_participants:
            missing = sorted(set(r.expected) - set(r.updates))
            self.notes.append(f"round {r.current} closes at its timeout without {', '.join(missing)}")
            return self._close(now)
        self.waits += 1
        self.notes.append(f"round {r.current}: {len(r.updates)} of at least {r.min_participants} updates after "
                        f"{self.timeout:g} s; waiting again")
        self.deadline = now + self.timeout
        return [self._global()]

    def _close(self, now) -> list[Out]:
        record = self.rounds.close()
        if record is None:
            return []
        dup = f", {self.resent_in_round} re-sent duplicates ignored" if self.resent_in_round else ""
        self.notes.append(f"round {record.round}: {len(record.participants)} updates, mean local loss "
                          f"{record.mean_local_loss:.3e}, checkpoint written ({now - self.opened:.2f} s){dup}")
        self.opened, self.resent_in_round = now, 0
        if self.rounds.done:
            return self._finish(now)
        self.deadline = now + self.timeout
        return [self._global()]

    def _finish(self, now: float | None = None) -> list[Out]:
        r = self.rounds
        if now is not None:
            self.train_wall_s = now - self.started
        save_model(self.workdir / "model.npz", self.spec, r.global_params,
                   {"rounds": r.completed, "strategy": self.strategy})
        self.deadline = None
        self.done = True
        return [self._global()]

    def next_deadline(self):
        return self.deadline

    def stats(self) -> dict:
        r = self.rounds
        out = {"phase": self.phase, "rejected": self.rejected, "waits": self.waits, "resent": self.resent}
        if r is not None:
            out.update(round=r.completed, rounds=r.rounds, updates_in=len(r.updates), train_wall_s=self.train_wall_s,
                       last_loss=r.history[-1].mean_local_loss if r.history else None)
        return out
