"""The maths the Byzantine-robust strategies share, as pure functions on stacked updates.

``X`` is the round's updates as rows, ``[n, d]`` float64 (``stack``: every parameter of a
client's model, flattened in the global model's order); ``f`` is the number of Byzantine
clients a rule is built to withstand. Each selection or coordinate-wise rule also says how
much each client counted (``share``, summing to 1): the fraction of the aggregate that came
from its values, 0 for a client the rule left out altogether (what ``fl_rounds.jsonl``
records as ``excluded``).

Sources: Krum and Multi-Krum, Blanchard et al., NeurIPS 2017; Bulyan, El Mhamdi et al.,
ICML 2018; coordinate-wise median and trimmed mean, Yin et al., ICML 2018; norm clipping,
Sun et al., 2019 ("Can you really backdoor federated learning?").
"""

from __future__ import annotations

import numpy as np

from fedgrid.agents.model_set import ModelSet
from fedgrid.server.strategies.base import ClientUpdate, Context, Strategy


def stack(models: list[dict[str, np.ndarray]]) -> np.ndarray:
    """The models as rows ``[n, d]`` (float64), parameters flattened in the first model's order."""
    names = list(models[0])
    return np.stack([np.concatenate([np.ravel(m[k]).astype(np.float64) for k in names]) for m in models])


def unstack(vec: np.ndarray, template: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``vec`` [d] back into ``template``'s names and shapes."""
    out, i = {}, 0
    for k, v in template.items():
        n = int(np.size(v))
        out[k] = vec[i:i + n].reshape(np.shape(v)).copy()
        i += n
    return out


def pairwise_sq(X: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances ``[n, n]`` between the rows (exact differences, not the
    Gram trick: two equal rows are at distance 0)."""
    diff = X[:, None, :] - X[None, :, :]
    return (diff * diff).sum(axis=2)  # a fixed-order reduction, the same bits on every CPU


def krum_scores(X: np.ndarray, f: int) -> np.ndarray:
    """Krum's score per row: the sum of its squared distances to its ``n - f - 2`` nearest
    other rows (Blanchard et al.). Needs ``n > 2f + 2``."""
    n = len(X)
    if n <= 2 * f + 2:
        raise ValueError(f"Krum needs n > 2f + 2 (n = {n}, f = {f})")
    d = pairwise_sq(X)
    near = np.sort(d + np.diag(np.full(n, np.inf)), axis=1)[:, :n - f - 2]
    return near.sum(axis=1)


def krum_select(X: np.ndarray, f: int, m: int) -> np.ndarray:
    """The indices of the ``m`` rows of lowest Krum score, in that order (ties: the lower
    index first). ``m = 1`` is Krum, ``m > 1`` Multi-Krum."""
    return np.argsort(krum_scores(X, f), kind="stable")[:m]


def coordinate_median(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the coordinate-wise median [d], share per row). For even ``n`` the mean of the two
    middle values; rows with equal values are ranked by index."""
    n = len(X)
    order = np.argsort(X, axis=0, kind="stable")
    mid = [n // 2] if n % 2 else [n // 2 - 1, n // 2]
    cols = np.arange(X.shape[1])
    vec = np.mean([X[order[j], cols] for j in mid], axis=0)
    return vec, _share(order[mid], n)


def trimmed_mean(X: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(the coordinate-wise mean of the values left after dropping the ``k`` largest and the
    ``k`` smallest [d], share per row). Needs ``n > 2k``."""
    n = len(X)
    if n <= 2 * k:
        raise ValueError(f"the trimmed mean needs n > 2k (n = {n}, k = {k})")
    order = np.argsort(X, axis=0, kind="stable")
    keep = order[k:n - k]
    return np.take_along_axis(X, keep, axis=0).mean(axis=0), _share(keep, n)


def weighted_median(X: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the coordinate-wise weighted median [d], share per row): per coordinate the smallest
    value whose cumulative weight (values sorted, ties by index) reaches half the total.
    With equal weights and odd ``n`` it is the median."""
    n = len(X)
    w = np.asarray(w, dtype=np.float64)
    order = np.argsort(X, axis=0, kind="stable")
    cum = np.cumsum(w[order], axis=0)
    j = np.argmax(cum >= 0.5 * w.sum() * (1 - 1e-12), axis=0)  # the first rank reaching half
    rows = order[j, np.arange(X.shape[1])]
    return X[rows, np.arange(X.shape[1])], _share(rows[None, :], n)


def bulyan(X: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bulyan (El Mhamdi et al.): select ``theta = n - 2f`` rows by Krum repeatedly (each time
    the best of those left, scored among those left), then per coordinate average the
    ``beta = theta - 2f`` selected values closest to their median. Needs ``n >= 4f + 3``.
    Returns (the aggregate [d], share per row, the selected indices)."""
    n = len(X)
    if n < 4 * f + 3:
        raise ValueError(f"Bulyan needs n >= 4f + 3 (n = {n}, f = {f})")
    left, chosen = list(range(n)), []
    for _ in range(n - 2 * f):
        if len(left) > 2 * f + 2:
            best = left[int(krum_select(X[left], f, 1)[0])]
        else:  # fewer left than Krum scores: the rest is taken in order
            best = left[0]
        chosen.append(best)
        left.remove(best)
    sel = np.array(chosen)
    S = X[sel]
    beta = len(sel) - 2 * f
    med = np.median(S, axis=0)
    closest = np.argsort(np.abs(S - med), axis=0, kind="stable")[:beta]
    vec = np.take_along_axis(S, closest, axis=0).mean(axis=0)
    return vec, _share(sel[closest], n), sel


def clip_factors(D: np.ndarray, tau: float) -> np.ndarray:
    """Per row of ``D`` (updates less the model they started from), the factor
    ``min(1, tau / ||D_i||)`` that brings its norm within ``tau``."""
    norms = np.linalg.norm(D, axis=1)
    with np.errstate(divide="ignore"):
        return np.where(norms > tau, tau / np.where(norms > 0, norms, 1.0), 1.0)


def _share(used: np.ndarray, n: int) -> np.ndarray:
    """Per row, the fraction of the entries of ``used`` (row indices, any shape) that are it."""
    counts = np.bincount(np.ravel(used), minlength=n).astype(np.float64)
    return counts / counts.sum()


# --- the strategies' shared glue ---------------------------------------------------------------

def whole(value: float, what: str, lo: int = 0) -> int:
    """A parameter that counts something (a float from the scenario): a whole number >= ``lo``."""
    if value != int(value) or value < lo:
        raise ValueError(f"{what} must be a whole number >= {lo}, not {value:g}")
    return int(value)


class RobustStrategy(Strategy):
    """A rule on the stacked updates (``rule(X, updates, current)`` -> (aggregate [d], share
    per row); the weights it reports are the shares, 0 for a client it left out. The rule's
    precondition (``needs(n)``: why ``n`` clients are too few, or None) is checked against the
    federation when the scenario is read; a round that closes with fewer participants than it
    needs falls back to the coordinate-wise median, which needs no ``f``."""

    def needs(self, n: int) -> str | None:
        """Why ``n`` participants are too few for this rule, or None."""
        return None

    @classmethod
    def from_context(cls, context: Context, **params: float) -> Strategy:
        rule = cls.build(context, **params)
        problem = rule.needs(len(context.clients))
        if problem:
            raise ValueError(f"{cls.name} with {len(context.clients)} clients: {problem}")
        return rule

    @classmethod
    def build(cls, context: Context, **params: float) -> RobustStrategy:
        return cls(**params)

    def rule(self, X: np.ndarray, updates: list[ClientUpdate], current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def aggregate_models(self, updates: list[ClientUpdate], current: ModelSet) -> tuple[ModelSet, dict[str, float]]:
        if not updates:
            raise ValueError("no updates to aggregate")
        X = stack([u.params for u in updates])
        if self.needs(len(updates)) is None:
            vec, share = self.rule(X, updates, stack([current.params])[0])
        else:
            vec, share = coordinate_median(X)
        return ModelSet(unstack(vec, updates[0].params)), {u.client: float(s) for u, s in zip(updates, share)}

    def aggregate(self, updates: list[ClientUpdate]) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        """``aggregate_models`` without the model the round started from (the rounds always
        pass it): the clipping rules then measure each change from the updates' coordinate-wise
        median."""
        if not updates:
            raise ValueError("no updates to aggregate")
        start = unstack(coordinate_median(stack([u.params for u in updates]))[0], updates[0].params)
        models, w = self.aggregate_models(updates, ModelSet(start))
        return models.params, w
