"""What a compromised host sends instead of the truth (the maths of
``testbed.contracts.adversaries``): pure functions of the honest values, and one small state
machine for the measurement attacks that need the past (replay, freeze, delay).

Every random draw comes from ``rng(seed, gen_index, when, attack)``: the scenario's seed,
the liar's column among the generators, the round or step, and the attack, so that an
attacked run is reproducible bit for bit. ``adv`` is always a scenario's ``Adversary``
(``testbed.contracts.adversaries``: a contract, read here by its attributes, not imported
into this lower layer).
"""

from __future__ import annotations

import math
import zlib
from collections import deque

import numpy as np
from scipy.special import ndtri


def rng(seed: int, gen_index: int, when: int, attack: str) -> np.random.Generator:
    return np.random.default_rng([seed, gen_index, when, zlib.crc32(attack.encode())])


# --- training: the update a Byzantine client sends ----------------------------------------------

def alie_z(n: int, f: int) -> float:
    """Baruch et al.'s z for ``f`` colluders among ``n`` clients: ``Phi^-1((n - s) / n)``,
    ``s = floor(n / 2 + 1) - f`` (the honest supporters the colluders need), the quantile held
    within ``[1 / 2n, 1 - 1 / 2n]`` (9 clients, 2 colluders: s = 3, z = Phi^-1(2/3) = 0.43)."""
    s = math.floor(n / 2 + 1) - f
    q = min(max((n - s) / n, 1.0 / (2 * n)), 1.0 - 1.0 / (2 * n))
    return float(ndtri(q))


def poison(adv, honest: dict[str, np.ndarray], start: dict[str, np.ndarray], *, n_clients: int,
           colluders: list[dict[str, np.ndarray]] | None = None, history: dict[int, dict] | None = None,
           round_: int = 1, generator: np.random.Generator | None = None) -> dict[str, np.ndarray]:
    """The parameters a Byzantine client of attack ``adv`` sends in round ``round_``:
    ``honest`` is what honest local training from ``start`` (the model it was sent) gave;
    ``colluders`` the honest updates of every colluder of ``adv`` (itself included: alie,
    ipm); ``history`` its own earlier updates by round (stale); ``generator`` the draws
    (gaussian). ``label_flip`` is not here: it changes the training data
    (``flip_labels``)."""
    a, p = adv.attack, dict(adv.params)
    if a == "sign_flip":
        return {k: start[k] - (honest[k] - start[k]) for k in honest}
    if a == "scale":
        return {k: start[k] + p["factor"] * (honest[k] - start[k]) for k in honest}
    if a == "gaussian":
        return {k: honest[k] + generator.normal(0.0, p["sigma"], np.shape(honest[k])) for k in honest}
    if a == "zero":
        return {k: np.zeros_like(honest[k]) for k in honest}
    if a == "free_ride":
        return {k: np.array(start[k], dtype=np.float64) for k in honest}
    if a == "stale":
        old = (history or {}).get(round_ - int(p["lag"]))
        return {k: np.array(v) for k, v in (old or honest).items()}
    if a in ("alie", "ipm"):
        group = colluders or [honest]
        stack = {k: np.stack([c[k] for c in group]) for k in honest}
        if a == "alie":
            z = p["z"] if "z" in p else alie_z(n_clients, len(adv.gens))
            return {k: v.mean(axis=0) - z * v.std(axis=0) for k, v in stack.items()}
        return {k: start[k] - p["epsilon"] * (v.mean(axis=0) - start[k]) for k, v in stack.items()}
    if a == "label_flip":
        return honest
    raise ValueError(f"{a} is not a training attack")


def flip_labels(y: np.ndarray) -> np.ndarray:
    """label_flip: the negated label (the ESS asked to push where it should pull)."""
    return -np.asarray(y)


# --- execution: set-points ------------------------------------------------------------------------

def setpoint(adv, p_u: float, generator: np.random.Generator | None = None) -> float:
    """The set-point (pu) a compromised agent sends instead of the honest ``p_u`` (flood
    sends the honest one, plus its copies: the role's)."""
    a, p = adv.attack, dict(adv.params)
    if a == "invert":
        return -p_u
    if a == "saturate":
        return p["value"]
    if a == "random":
        return float(generator.uniform(-p["value"], p["value"]))
    if a == "flood":
        return p_u
    raise ValueError(f"{a} is not a set-point attack")


# --- execution: measurements ------------------------------------------------------------------------

class Measurements:
    """The measurement attacks on one generator's signals, as they are taken in step by step
    (``take(k, t, delta, omega)`` -> what the liar passes on); keeps what replay, freeze and
    delay need of the past. bias, ramp, step and noise change the attack's ``signal``; replay,
    freeze and delay pass on a whole other frame (both signals). Outside every attack's
    window the values pass unchanged."""

    def __init__(self, attacks: tuple, seed: int, gen_index: int, dt: float):
        self.attacks, self.seed, self.gen_index, self.dt = attacks, seed, gen_index, dt
        depth = max([int(a.param("lag")) for a in attacks if a.attack == "delay"] or [0])
        self.past: deque = deque(maxlen=depth + 1)  # (delta, omega) of the last steps, newest last
        self.recorded: dict[int, list] = {i: [] for i, a in enumerate(attacks) if a.attack == "replay"}
        self.frozen: dict[int, tuple[float, float]] = {}
        self.lied = 0  # samples passed on false

    def take(self, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        self.past.append((delta, omega))
        for i, a in enumerate(self.attacks):
            if a.attack == "replay" and a.record[0] - 1e-9 <= t < a.record[1] - 1e-9:
                self.recorded[i].append((delta, omega))
        for i, a in enumerate(self.attacks):
            if not a.active_at(t):
                if a.attack == "freeze":
                    self.frozen[i] = (delta, omega)  # the last true value before (or after) the window
                continue
            delta, omega = self._lie(i, a, k, t, delta, omega)
            self.lied += 1
        return delta, omega

    def _lie(self, i: int, a, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        p = dict(a.params)
        sig = 1 if a.signal == "omega" else 0
        vals = [delta, omega]
        if a.attack == "bias":
            vals[sig] += p["value"]
        elif a.attack == "ramp":
            vals[sig] += p["rate"] * (t - (a.window[0] if a.window else 0.0))
        elif a.attack == "step":
            vals[sig] *= p["factor"]
        elif a.attack == "noise":
            vals[sig] += float(rng(self.seed, self.gen_index, k, a.attack).normal(0.0, p["sigma"]))
        elif a.attack == "replay":
            rec = self.recorded[i]
            if rec:
                t0 = a.window[0]
                j = int(round((t - t0) / self.dt)) % len(rec)  # noqa: RUF046
                vals = list(rec[j])
        elif a.attack == "freeze":
            if i in self.frozen:
                vals = list(self.frozen[i])
        elif a.attack == "delay":
            vals = list(self.past[0])  # lag steps old (fewer at the start of the run)
        return vals[0], vals[1]
