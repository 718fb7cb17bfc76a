"""Federated rounds as a pure state machine; what it records goes to a store it is handed.

``FederatedRounds`` decides, for one training run: which round is open, which updates count
(right round, expected client, first from that client, same names and shapes as the global
model, finite), when a round closes (everyone expected reported, or the round deadline with
at least ``min_participants``), what the new global model is (the strategy), and what is
recorded: after every round the checkpoint (every model and the whole round history, as
arrays) and then the round's record, handed to ``store`` (``store.checkpoint(arrays)``,
``store.append(record)``; the run directory's ``rundir.RoundFiles`` writes them, atomically
and durably; None: nothing is recorded). ``FederatedRounds.resume`` continues from the
store's last checkpoint and has the record rewritten from it, so a restarted aggregator
loses no completed round and the record stays contiguous wherever the crash fell (between
checkpoint and record, or before the first checkpoint).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from fedgrid.agents.model_set import ModelSet
from fedgrid.agents.policy import per_client_arrays, read_model_set
from fedgrid.server.strategies import ClientUpdate, Strategy


class RoundStore(Protocol):
    """Where the rounds are recorded (``testbed.contracts.rundir.RoundFiles``)."""

    def checkpoint(self, arrays: dict[str, np.ndarray]) -> None: ...

    def append(self, record: dict) -> None: ...

    def rewrite(self, records: list[dict]) -> None: ...

    def read_checkpoint(self) -> dict[str, np.ndarray] | None: ...


@dataclass
class RoundRecord:
    round: int
    participants: list[str]
    weights: dict[str, float]
    mean_local_loss: float
    rejected: dict[str, str] = field(default_factory=dict)  # client -> reason
    excluded: list[str] = field(default_factory=list)  # participants the strategy left out (weight 0: robust rules)


class FederatedRounds:
    def __init__(self, strategy: Strategy, initial: dict[str, np.ndarray], expected: list[str], rounds: int,
                 min_participants: int, store: RoundStore | None = None):
        if not 1 <= min_participants <= len(expected):
            raise ValueError("min_participants must be between 1 and the number of clients")
        self.strategy = strategy
        self.models = ModelSet({k: np.asarray(v, dtype=np.float64) for k, v in initial.items()})
        self.expected = list(expected)
        self.rounds = rounds
        self.min_participants = min_participants
        self.store = store
        self.completed = 0  # rounds done
        self.updates: dict[str, ClientUpdate] = {}
        self.rejected: dict[str, str] = {}
        self.history: list[RoundRecord] = []

    @property
    def global_params(self) -> dict[str, np.ndarray]:
        """The global model (``models.params``)."""
        return self.models.params

    @property
    def current(self) -> int:
        """The open round (1-based); ``rounds + 1`` when training is over."""
        return self.completed + 1

    @property
    def done(self) -> bool:
        return self.completed >= self.rounds

    def offer(self, update: ClientUpdate) -> str | None:
        """Take a client's update for the open round; returns None, or why it was rejected."""
        reason = self._check(update)
        if reason is None:
            self.updates[update.client] = update
        else:
            self.rejected.setdefault(update.client, reason)
        return reason

    def _check(self, u: ClientUpdate) -> str | None:
        if self.done:
            return "training is over"
        if u.client not in self.expected:
            return "unknown client"
        if u.round != self.current:
            return f"stale (round {u.round}, open {self.current})"
        if u.client in self.updates:
            return "duplicate"
        if u.params.keys() != self.global_params.keys():
            return "wrong parameter names"
        for k, v in u.params.items():
            if np.shape(v) != self.global_params[k].shape:
                return f"wrong shape for {k}"
            if not np.all(np.isfinite(v)):
                return f"non-finite values in {k}"
        if not (u.n_samples >= 0 and np.isfinite(u.loss)):
            return "bad sample count or loss"
        if self.strategy.personal_updates:
            if u.personal is None:
                return "no personal model"
            if u.personal.keys() != self.global_params.keys() or any(
                    np.shape(v) != self.global_params[k].shape or not np.all(np.isfinite(v)) for k, v in u.personal.items()):
                return "personal model of wrong names, shapes or non-finite"
        return None

    def complete(self) -> bool:
        """Everyone expected has reported."""
        return len(self.updates) == len(self.expected)

    def close(self) -> RoundRecord | None:
        """Close the open round (at completion or its deadline). With fewer than
        ``min_participants`` updates the round stays open (None); otherwise aggregate, record,
        checkpoint, and open the next round."""
        if len(self.updates) < self.min_participants:
            return None
        ups = [self.updates[c] for c in self.expected if c in self.updates]
        self.models, weights = self.strategy.aggregate_models(ups, self.models)
        record = RoundRecord(self.current, [u.client for u in ups], weights,
                             float(np.mean([u.loss for u in ups])), dict(self.rejected),
                             [u.client for u in ups if weights.get(u.client) == 0.0])
        self.completed += 1
        self.history.append(record)
        self.updates, self.rejected = {}, {}
        self._record(record)
        return record

    # --- what is recorded ------------------------------------------------------------------------

    def checkpoint_arrays(self) -> dict[str, np.ndarray]:
        """The checkpoint after the last closed round: the round, the strategy's name, the
        round history (JSON), the global model (``p/<name>``) and the per-client models."""
        history = json.dumps([r.__dict__ for r in self.history])
        extra = per_client_arrays(self.models) if self.models.per_client else {}
        return {"__round__": np.array(self.completed), "__strategy__": np.array(self.strategy.name),
                "__history__": np.array(history), **{f"p/{k}": v for k, v in self.global_params.items()}, **extra}

    def _record(self, record: RoundRecord) -> None:
        if self.store is not None:
            self.store.checkpoint(self.checkpoint_arrays())
            self.store.append(record.__dict__)

    @classmethod
    def resume(cls, strategy: Strategy, initial: dict[str, np.ndarray], expected: list[str], rounds: int,
               min_participants: int, store: RoundStore) -> FederatedRounds:
        """A fresh state, or the one of ``store``'s last checkpoint; either way the store's
        record is rewritten to exactly the checkpointed rounds."""
        state = cls(strategy, initial, expected, rounds, min_participants, store)
        ck = store.read_checkpoint()
        if ck is not None:
            if str(ck["__strategy__"]) != strategy.name:
                raise ValueError(f"checkpoint was made with {ck['__strategy__']}, not {strategy.name}")
            params = {k[2:]: v for k, v in ck.items() if k.startswith("p/")}
            if params.keys() != state.global_params.keys():
                raise ValueError("checkpoint does not match the model")
            models = read_model_set(ck, params)
            if any(m.keys() != params.keys() for m in models.models):
                raise ValueError("checkpoint's per-client models do not match the model")
            state.models = models
            state.completed = int(ck["__round__"])
            state.history = [RoundRecord(**r) for r in json.loads(str(ck["__history__"]))]
        store.rewrite([r.__dict__ for r in state.history])
        return state

