"""``alie`` ("a little is enough", Baruch, Baruch, Goldberg, NeurIPS 2019): mean - z std
of the colluders' honest updates, coordinate-wise."""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtri

from fedgrid.agents.attacks.base import TRAINING, Attack, PoisonContext


def alie_z(n: int, f: int) -> float:
    """Baruch et al.'s z for ``f`` colluders among ``n`` clients: ``Phi^-1((n - s) / n)``,
    ``s = floor(n / 2 + 1) - f`` (the honest supporters the colluders need), the quantile held
    within ``[1 / 2n, 1 - 1 / 2n]`` (9 clients, 2 colluders: s = 3, z = Phi^-1(2/3) = 0.43)."""
    s = math.floor(n / 2 + 1) - f
    q = min(max((n - s) / n, 1.0 / (2 * n)), 1.0 - 1.0 / (2 * n))
    return float(ndtri(q))


class Alie(Attack):
    name, stage = "alie", TRAINING
    params = {"z": None}
    summary = "mean - z std of the colluders' honest updates (z from n and f unless given)"
    source = "Baruch et al., NeurIPS 2019"
    colluding = True

    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        group = ctx.colluders or [honest]
        z = params["z"] if "z" in params else alie_z(ctx.n_clients, ctx.n_colluders)
        return {k: v.mean(axis=0) - z * v.std(axis=0) for k, v in ((k, np.stack([c[k] for c in group])) for k in honest)}
