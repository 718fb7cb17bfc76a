"""The aggregator of the execute phase: it serves the trained models (sans-IO).

It loads the run directory's ``model.npz`` (``rundir.read_model``) and answers ``get
fl/model`` with it: the global model (``params``), and with per-client models (clustered,
FedPer, Ditto) beside it the distinct ``models`` and their ``assign`` {client: index}, each
agent running its own entry. A scenario without a trained model in the run directory is
served nothing (a note says how to train it): an agent that needs a model does not get
ready. The train phase's aggregator is ``RoundRunner`` (``round_runner``).
"""

from __future__ import annotations

from pathlib import Path

from fedgrid.agents.model_set import ModelSet
from fedgrid.agents.policy import ModelSpec
from fedgrid.testbed.contracts.names import AGGREGATOR, Phase
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.rundir import MODEL_FILE, read_model
from fedgrid.testbed.contracts.scenario import Scenario


def model_body(round_: int, models: ModelSet, done: int) -> dict:
    """An ``fl_global`` body: the global model, and the per-client models when there are."""
    body = {"round": round_, "params": models.params, "done": done}
    if models.per_client:
        body.update(models=list(models.models), assign=dict(models.assign))
    return body


class ModelServer(Role):
    name = AGGREGATOR
    queryable = "fl/model"

    def __init__(self, scenario: Scenario, workdir: Path | None = None):
        super().__init__()
        self.models: ModelSet | None = None  # every model served (None: none)
        self.served_round = 0  # the rounds the served model was trained for
        if scenario.training is None:
            return
        workdir = Path(workdir or ".")
        found = read_model(workdir)
        if found is None:
            self.notes.append(f"no trained model in {workdir / MODEL_FILE}: agents that need one will not get "
                              "ready (train it first: testbed up/run without --remote, or --retrain)")
            return
        spec, self.models, meta = found
        want = ModelSpec.from_training(scenario.training)
        if spec != want:
            raise ValueError(f"{workdir / MODEL_FILE} was trained for {spec}, the scenario wants {want}")
        self.served_round = int(meta.get("rounds", 0))

    def answer(self, topic: str) -> list[Out]:
        """The reply to ``get fl/model``: the trained models (none without them)."""
        if self.models is None:
            return []
        return [Out(topic, "fl_global", model_body(self.served_round, self.models, 1))]

    def stats(self) -> dict:
        return {"phase": Phase.EXECUTE, "rejected": self.rejected, "round": self.served_round,
                "served": self.models is not None}
