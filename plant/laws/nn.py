"""The learned law: ``P_u = -(Pa_hat - P_d)``, ``Pa_hat`` the global model's estimate of the
accelerating power from the generator's own features (``agents.policy``), fully local."""

from __future__ import annotations

from fedgrid.plant.laws.base import ControlLaw, LocalInputs
from fedgrid.plant.laws.formulas import feedback_linearizing
from fedgrid.plant.modes import Mode, Source


class Learned(ControlLaw):
    name = Mode.NN
    code = Source.NN.code
    summary = "the learned global model, fully local (needs a training section)"
    computed_by = "agent"
    needs_model = True
    fallback = True
    colour = "#c44e52"

    @staticmethod
    def local(x: LocalInputs) -> float:
        p_a_hat = x.policy.p_a_hat(x.omega, x.delta_dev, x.rocof, x.t)
        return feedback_linearizing(p_a_hat, x.omega, x.delta_dev, x.alpha, x.beta)
