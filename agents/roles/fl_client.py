"""The agent role of generator Gi during federated training (sans-IO).

It asks the aggregator for the current global model (``get fl/model``, repeated until one
arrives), and on every global model of a new round: loads it, trains on its own recorded
data (the labels of ``training.target``: ``agents.targets``; the rows ``training.balance``
keeps, if set: ``agents.balance``) (``train_local``, seeded by scenario seed, generator and round, so a round's update is
the same whenever it is computed), and sends the update on ``fl/update/<Gi>``. A global
model of a round it already answered makes it send the same update again (a restarted
aggregator may have lost it; the aggregator drops true duplicates). When the aggregator's
liveliness comes back after it was gone (a restarted aggregator, or this client's own
session reconnected after a hang) it asks for the model again: broadcasts sent meanwhile
did not reach it. On the final model (``done = 1``) it leaves: execution fetches the model
again, like any (re)joining agent.

Per-client models (``fl_global`` with ``models`` and ``assign``): the client trains from
its own entry (its group's model, or its FedPer model), the global model when it has none.
Under a strategy whose ``local_plan`` asks for a personal model (Ditto), it trains the
global model as usual and, beside it, its personal model towards the round's global model
(``training.ditto_update``), and sends both (``fl_update.personal``). A model set of another
architecture, or one assigning models to clients outside the federation, is rejected
(``rejected``, ``problem``).

A Byzantine client (``scenario.adversaries``, stage ``training``) sends what its
``TrainingLies`` (``training_lies``) makes of its honest update. Its local training is its
``work``: the delivery (``shells.delivery``) runs it before the model reaches ``handle``, on a
pool with the other clients' under ``testbed run``, and hands it the result.

Emulated links: a global model lost on ``aggregator->Gi`` (its fate is a hash of round and
broadcast attempt, the envelope's ``step``) is dropped; the update carries the attempt of
the model it answers, so the aggregator can tell its fate on ``Gi->aggregator``.
"""

from __future__ import annotations

from fedgrid.agents import training
from fedgrid.agents.model_set import ModelSet
from fedgrid.agents.policy import ModelSpec
from fedgrid.agents.roles.training_lies import TrainingLies
from fedgrid.agents.training import LocalData, TrainSettings, ditto_update, fit_arrays, local_update, round_seed
from fedgrid.server.strategies import local_plan
from fedgrid.testbed.contracts.names import AGGREGATOR, agent_role
from fedgrid.testbed.contracts.netem import Links
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.scenario import Scenario

MODEL_QUERY_RETRY_S = 1.0  # wall s between asks while no global model has arrived


class FLClientRole(Role):
    def __init__(self, gen: str, scenario: Scenario, data: LocalData, lies: TrainingLies | None = None):
        super().__init__()
        if scenario.training is None:
            raise ValueError(f"{scenario.name} has no training section")
        if len(data) == 0:
            raise ValueError(f"{gen}: no recorded samples to train on")
        tr = scenario.training
        self.gen = gen
        self.gen_index = scenario.generators.index(gen)
        self.name = agent_role(gen)
        self.subscriptions = ("fl/global",)
        self.seed = scenario.seed
        self.spec = ModelSpec.from_training(tr)
        self.settings = TrainSettings(tr.epochs, tr.batch_size, tr.learning_rate, tr.fedprox_mu)
        self.x, self.y = fit_arrays(data, tr.target, tr.balance, self.spec)
        self.lies = lies  # a Byzantine client's training attacks (scenario.adversaries), None if honest
        self._handed: tuple | None = None  # (message, its local training's result), run by the delivery
        self.trained_round = 0
        self.last_update: Out | None = None
        self.last_loss: float | None = None
        self.final_round = 0
        self.query_at: float | None = None
        self.problem = ""
        self.train_s = 0.0  # wall time spent in local training (a measurement, for `bench fl`)
        self.links = Links(scenario.network, scenario.seed)
        self.aggregator_gone = False
        fed = scenario.federation
        self.clients = tuple(fed.clients)
        self.plan = local_plan(fed.strategy, fed.strategy_params)
        self.model_entry = -1  # the index of the model it last trained from in the round's set; -1 the global one

    @property
    def poisoned(self) -> int:
        """Updates it sent false."""
        return self.lies.poisoned if self.lies is not None else 0

    def start(self, now):
        return self._ask(now)

    def _ask(self, now) -> list[Out]:
        self.query_at = now + MODEL_QUERY_RETRY_S
        return [Out("fl/model", "get", {})]

    def on_timer(self, now):
        if self.query_at is not None and now >= self.query_at:
            return self._ask(now)
        return []

    def next_deadline(self):
        return self.query_at

    def on_peer(self, peer, alive, now):
        if peer != AGGREGATOR or self.done:
            return []
        if not alive:
            self.aggregator_gone = True
            return []
        if self.aggregator_gone:
            self.aggregator_gone = False
            return self._ask(now)
        return []

    def _models(self, body: dict) -> ModelSet | None:
        """The round's models from an ``fl_global`` body, or None (``problem`` says why)."""
        try:
            models = ModelSet(body["params"], tuple(body.get("models", ())), dict(body.get("assign", {})))
            problem = models.problem(self.spec.check, self.clients)
        except (ValueError, TypeError, AttributeError) as exc:
            problem = f"malformed model set: {exc}"
        if problem:
            self.problem = problem[:200]
            return None
        return models

    def _job(self, models: ModelSet, r: int) -> tuple:
        """The local training a round's models ask for: (function, args)."""
        seed = round_seed(self.seed, self.gen_index, r)
        lam = self.plan.personal_lambda
        y = self.lies.labels(self.y, r) if self.lies is not None else self.y
        if lam is not None:
            return ditto_update, (self.spec, self.settings, self.x, y, models.params, models.for_client(self.gen),
                                  lam, seed)
        return local_update, (self.spec, self.settings, self.x, y, models.for_client(self.gen), seed)

    def handle(self, topic, msg, now):
        handed, self._handed = self._handed, None
        if msg.kind != "fl_global":  # fl/global is the aggregator's (the delivery checked the sender)
            self.rejected += 1
            return []
        r = msg.body["round"]
        models = self._models(msg.body)
        if models is None:
            self.rejected += 1
            return []
        if not msg.body["done"] and not self.links.fate(AGGREGATOR, self.gen, "fl_global", msg.step, None, r):
            return []  # lost on its emulated link (counted in the ledger)
        self.query_at = None
        if msg.body["done"]:
            self.final_round = r
            self.done = True
            return []
        if r < self.trained_round or r == 0:
            self.rejected += 1  # stale
            return []
        if r == self.trained_round:
            return [self.last_update._replace(step=msg.step)]
        if handed is not None and handed[0] is msg:
            result = handed[1]
        else:  # called without a delivery (a test): the same computation, here
            fn, args = self._job(models, r)
            result = fn(*args, self.pulse)
        new_params, self.last_loss, train_s = result[:3]
        if self.lies is not None:
            new_params = self.lies.lie(new_params, models, r, self.pulse)
        self.train_s += train_s
        self.trained_round = r
        self.model_entry = models.entry(self.gen)
        body = {"gen": self.gen, "round": r, "params": new_params, "n_samples": len(self.x), "loss": self.last_loss}
        if len(result) > 3:
            body["personal"] = result[3]
        self.last_update = Out(f"fl/update/{self.gen}", "fl_update", body, step=msg.step)
        return [self.last_update]

    def work(self, topic, msg):
        """The local training a new round's global model starts (``local_update``, or
        ``ditto_update``)."""
        b = msg.body
        r = b.get("round")
        if (msg.kind != "fl_global" or b.get("done") or not isinstance(r, int)
                or r <= self.trained_round or not isinstance(b.get("params"), dict)
                or not self.links.peek(AGGREGATOR, self.gen, "fl_global", msg.step, None, r)):  # lost: not trained
            return None
        models = self._models(b)
        return None if models is None else self._job(models, r)

    def take_work(self, msg, result) -> None:
        self._handed = (msg, result)

    def warm_up(self) -> None:
        training.warm_up()

    def stats(self) -> dict:
        return {"trained_round": self.trained_round, "loss": self.last_loss, "samples": len(self.x), "train_s": self.train_s,
                "final_round": self.final_round, "rejected": self.rejected, "problem": self.problem,
                "model_entry": self.model_entry, "poisoned": self.poisoned,
                **self.links.stats()}

