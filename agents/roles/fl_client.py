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

Emulated links: a global model lost on ``aggregator->Gi`` (its fate is a hash of round and
broadcast attempt, the envelope's ``step``) is dropped; the update carries the attempt of
the model it answers, so the aggregator can tell its fate on ``Gi->aggregator``.
"""

from __future__ import annotations

from fedgrid.agents import attacks, training
from fedgrid.agents.balance import balanced_index
from fedgrid.agents.model_set import ModelSet
from fedgrid.agents.policy import ModelSpec
from fedgrid.agents.targets import with_target
from fedgrid.agents.training import LocalData, TrainSettings, ditto_update, local_update, round_seed
from fedgrid.server.strategies import local_plan
from fedgrid.testbed.contracts.adversaries import TRAINING, of_stage
from fedgrid.testbed.contracts.names import AGGREGATOR, agent_role
from fedgrid.testbed.contracts.netem import Links
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.scenario import Scenario

MODEL_QUERY_RETRY_S = 1.0  # wall s between asks while no global model has arrived


class FLClientRole(Role):
    def __init__(self, gen: str, scenario: Scenario, data: LocalData, peers: dict[str, LocalData] | None = None):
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
        self.scenario_gens = scenario.generators
        self.spec = ModelSpec.from_training(tr)
        self.settings = TrainSettings(tr.epochs, tr.batch_size, tr.learning_rate, tr.fedprox_mu)
        self.x, self.y = self._xy(data, tr)
        # a Byzantine client (scenario.adversaries): its attacks, and its colluders' data (alie, ipm:
        # ``peers``, shared with it on a side channel), to compute their honest updates too
        self.attacks = of_stage(scenario.adversaries, TRAINING, gen)
        self.colluders = {g: self._xy(peers[g], tr) for a in self.attacks if a.attack in ("alie", "ipm")
                          for g in a.gens if g != gen}
        self.honest_updates: dict[int, dict] = {}  # stale: its own honest updates by round
        self.poisoned = 0  # updates sent false
        self._ahead: tuple | None = None  # (params, seed, local_update's result) computed by the shell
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

    def _xy(self, data: LocalData, tr) -> tuple:
        data = with_target(data, tr.target)  # training.target: the recorded label, or its transient part
        if tr.balance is not None:  # training.balance: the transient whole, the settled tail subsampled
            data = data.subset(balanced_index(data.t, tr.balance))
        return data.xy(self.spec.use_rocof, self.spec.scaling)

    def attack_in(self, r: int):
        """The training attack this client carries out in round ``r``, or None."""
        return next((a for a in self.attacks if a.active_round(r)), None)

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
        adv = self.attack_in(r)
        y = attacks.flip_labels(self.y) if adv is not None and adv.attack == "label_flip" else self.y
        if lam is not None:
            return ditto_update, (self.spec, self.settings, self.x, y, models.params, models.for_client(self.gen),
                                  lam, seed)
        return local_update, (self.spec, self.settings, self.x, y, models.for_client(self.gen), seed)

    def _lie(self, honest: dict, models: ModelSet, r: int) -> dict:
        """What this client sends in round ``r``: ``honest``, or what its attack makes of it."""
        adv = self.attack_in(r)
        if any(a.attack == "stale" for a in self.attacks):
            self.honest_updates[r] = honest
        if adv is None:
            return honest
        group = None
        if adv.attack in ("alie", "ipm"):  # every colluder's honest update of this round, in the attack's order
            group = []
            for g in adv.gens:
                if g == self.gen:
                    group.append(honest)
                else:
                    x, y = self.colluders[g]
                    seed = round_seed(self.seed, self.scenario_gens.index(g), r)
                    group.append(local_update(self.spec, self.settings, x, y, models.for_client(g), seed, self.pulse)[0])
        self.poisoned += 1
        return attacks.poison(adv, honest, models.for_client(self.gen), n_clients=len(self.clients), colluders=group,
                              history=self.honest_updates, round_=r,
                              generator=attacks.rng(self.seed, self.gen_index, r, adv.attack))

    def handle(self, topic, msg, now):
        if msg.kind != "fl_global" or msg.src != AGGREGATOR:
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
        fn, args = self._job(models, r)
        ahead, self._ahead = self._ahead, None
        if ahead is not None and len(ahead[0]) == len(args) and all(_same(a, b) for a, b in zip(ahead[0], args)):
            result = ahead[1]
        else:
            result = fn(*args, self.pulse)
        new_params, self.last_loss, train_s = result[:3]
        new_params = self._lie(new_params, models, r)
        self.train_s += train_s
        self.trained_round = r
        self.model_entry = models.entry(self.gen)
        body = {"gen": self.gen, "round": r, "params": new_params, "n_samples": len(self.x), "loss": self.last_loss}
        if len(result) > 3:
            body["personal"] = result[3]
        self.last_update = Out(f"fl/update/{self.gen}", "fl_update", body, step=msg.step)
        return [self.last_update]

    def work(self, topic, msg):
        """The local training a new round's global model would start (``local_update``, or
        ``ditto_update``)."""
        b = msg.body
        r = b.get("round")
        if (msg.kind != "fl_global" or msg.src != AGGREGATOR or b.get("done") or not isinstance(r, int)
                or r <= self.trained_round or not isinstance(b.get("params"), dict)):
            return None
        models = self._models(b)
        return None if models is None else self._job(models, r)

    def take_work(self, args, result) -> None:
        self._ahead = (args, result)

    def warm_up(self) -> None:
        training.warm_up()

    def stats(self) -> dict:
        return {"trained_round": self.trained_round, "loss": self.last_loss, "samples": len(self.x), "train_s": self.train_s,
                "final_round": self.final_round, "rejected": self.rejected, "problem": self.problem,
                "model_entry": self.model_entry, "poisoned": self.poisoned,
                **self.links.stats()}


def _same(a, b) -> bool:
    """The same argument of a local training: the same object, or an equal number."""
    return a is b or (isinstance(a, (int, float)) and isinstance(b, (int, float)) and a == b)
