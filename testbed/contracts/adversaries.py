"""The scenario's adversaries (pure): who lies, how, and when.

An ``Adversary`` is one compromised host's attack, or several colluding hosts' one attack
(``gens``). The attack is carried out inside the attacker's own role, by the process that
lies, never by the plant rewriting traffic (``agents.attacks`` is the registry: one module
per attack, with its maths and the hook its role calls):

- **training** (the FL client of each of ``gens``, in rounds ``rounds``): what it sends as
  its update ``theta`` after honest local training from the global model ``theta_G``
  (``Delta = theta - theta_G``):
  ``sign_flip`` theta_G - Delta; ``scale`` theta_G + factor Delta; ``gaussian`` theta +
  N(0, sigma^2) per parameter; ``zero`` every parameter 0; ``alie`` ("a little is enough",
  Baruch et al., NeurIPS 2019) mean - z std of the colluders' honest updates, coordinate-wise,
  z from the normal quantile ``Phi^-1((n - s) / n)``, ``s = floor(n / 2 + 1) - f`` (n the
  federation's clients, f the colluders) unless given; ``ipm`` (inner product manipulation,
  Xie et al., UAI 2019) theta_G - epsilon mean(Delta) over the colluders' honest changes;
  ``label_flip`` trains on the negated label; ``stale`` resends its update of ``lag`` rounds
  before (round 1..lag: honest); ``free_ride`` returns theta_G untrained.
- **measurement** (false data injection, in the simulated window ``window``, on signal
  ``signal`` of each generator of ``gens``): ``bias`` + value; ``ramp`` + rate (t - t0);
  ``step`` x factor; ``noise`` + N(0, sigma^2); ``replay`` the frames of the simulated window
  ``record`` played back in a loop; ``freeze`` the last value before the window; ``delay``
  the value ``lag`` steps old. ``target: local_pmu``: the agent's own PMU as the agent takes
  it in (under dpfl / nn it acts on it); ``target: pdc``: the generator's entry of the PDC
  feed as the center takes it in (a compromised PDC or WAN path: the center's process lies
  to itself, the plant sends the truth).
- **setpoint** (the agent's ESS set-point, in the window): ``invert`` -P_u; ``saturate``
  the constant ``value`` pu; ``random`` uniform in [-value, value] pu; ``flood`` the honest
  action plus ``copies`` stale copies of it per step (under ``up`` the router drops the
  copies that follow within 0.1 ms, ``access.rate_caps``; the plant never applies a copy, and
  names the flooder at its 256th: ``plant.roles.plant.REPEATS_NAMED``).

Every random draw comes from the scenario's seed (``agents.attacks.rng``): an attacked
scenario is as reproducible as a clean one.
"""

from __future__ import annotations

from dataclasses import dataclass

from fedgrid.agents import attacks
from fedgrid.agents.attacks.base import MEASUREMENT, SETPOINT, TRAINING

__all__ = ["ATTACKS", "FDI_TARGETS", "MEASUREMENT", "SETPOINT", "SIGNALS", "TRAINING", "Adversary",
           "attackers_in_round", "of_stage"]

ATTACKS: dict[str, tuple[str, dict[str, float | None]]] = {
    name: (cls.stage, dict(cls.params)) for name, cls in attacks.REGISTRY.items() if name in attacks.BUILT_IN}
"""The built-in attacks: name -> (stage, {parameter: default}); None: required (or, for alie's
z, computed). A user's attack (``module:Class``) is the registry's once resolved."""
FDI_TARGETS = ("local_pmu", "pdc")  # where a measurement attack lies
SIGNALS = ("omega", "delta")


@dataclass(frozen=True)
class Adversary:
    gens: tuple[str, ...]  # the compromised generators' hosts (more than one: they collude)
    attack: str  # the registry's name of the attack, or a user's module:Class (agents.attacks.resolve)
    rounds: tuple[int, int] | None = None  # training: rounds r0..r1 (None: every round)
    window: tuple[float, float] | None = None  # execution: simulated s, t0 <= t < t1 (None: the whole run)
    target: str = "local_pmu"  # measurement: local_pmu | pdc
    signal: str = "omega"  # measurement: omega | delta
    record: tuple[float, float] | None = None  # replay: the simulated window played back
    params: tuple[tuple[str, float], ...] = ()  # the attack's parameters, defaults filled in (alie's z may be absent)

    @property
    def stage(self) -> str:
        return attacks.resolve(self.attack).stage

    def active_round(self, r: int) -> bool:
        return self.rounds is None or self.rounds[0] <= r <= self.rounds[1]

    def active_at(self, t: float) -> bool:
        return self.window is None or self.window[0] - 1e-9 <= t < self.window[1] - 1e-9

    def describe(self) -> str:
        who = ", ".join(self.gens)
        extra = ", ".join(f"{k} = {v:g}" for k, v in self.params)
        when = (f" in rounds {self.rounds[0]}..{self.rounds[1]}" if self.rounds else
                f" for {self.window[0]:g} <= t < {self.window[1]:g} s" if self.window else "")
        where = f" on the {self.target} {self.signal}" if self.stage == MEASUREMENT else ""
        return f"{self.attack}{where} by {who}{when}" + (f" ({extra})" if extra else "")

    def to_dict(self) -> dict:
        out: dict = {"gen": list(self.gens) if len(self.gens) > 1 else self.gens[0], "attack": self.attack}
        for key in ("rounds", "window", "record"):
            if getattr(self, key) is not None:
                out[key] = list(getattr(self, key))
        if self.stage == MEASUREMENT:
            out.update(target=self.target, signal=self.signal)
        whole = attacks.resolve(self.attack).whole
        params = {k: (int(v) if k in whole else v) for k, v in self.params}
        if self.attack in attacks.BUILT_IN:
            out.update(params)
        elif params:
            out["params"] = params
        return out


def of_stage(adversaries, stage: str, gen: str) -> tuple[Adversary, ...]:
    """The adversaries of ``stage`` that ``gen``'s host carries out."""
    return tuple(a for a in adversaries if a.stage == stage and gen in a.gens)


def attackers_in_round(adversaries, r: int) -> set[str]:
    """The generators whose FL client lies in round ``r`` (the ground truth of detection)."""
    return {g for a in adversaries if a.stage == TRAINING and a.active_round(r) for g in a.gens}
