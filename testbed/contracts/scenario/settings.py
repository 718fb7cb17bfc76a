"""The resolved scenario: frozen settings per section, every default filled in, and
``Scenario.to_dict`` (what a run directory's ``scenario.yaml`` holds).

The settings take their defaults from the schema tables (``schema``; written once there);
a default that depends on other keys (``runtime.fallback``, ``federation.min_participants``)
is resolved by ``parsing.parse_scenario``, and the dataclass holds the value without those
keys. Units as in the schema: pu on 100 MVA, rad, rad/s, simulated s, wall s.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from fedgrid.agents.balance import Balance
from fedgrid.plant.ess import EssRatings
from fedgrid.plant.faults import FaultSpec, GridEvent, contingency_events
from fedgrid.plant.modes import Mode
from fedgrid.plant.network import DEFAULT_CASE
from fedgrid.plant.trajectory import step_index
from fedgrid.testbed.contracts.adversaries import Adversary
from fedgrid.testbed.contracts.netem import FIELD_KINDS, LinkFault
from fedgrid.testbed.contracts.outages import Outage
from fedgrid.testbed.contracts.scenario.schema import (
    DEFAULT_REFERENCE,
    ESS_RATING_FIELDS,
    FEDERATION_FIELDS,
    NEEDS_P,
    NEEDS_STEPS,
    PLANT_FIELDS,
    RUNTIME_FIELDS,
    TRAINING_FIELDS,
)


@dataclass(frozen=True)
class RuntimeSettings:
    clock: str = RUNTIME_FIELDS["clock"].default
    speed: float = RUNTIME_FIELDS["speed"].default
    step_deadline_s: float = RUNTIME_FIELDS["step_deadline_s"].default
    command_deadline_s: float = RUNTIME_FIELDS["command_deadline_s"].default
    start_timeout_s: float = RUNTIME_FIELDS["start_timeout_s"].default
    fallback: str = Mode.DPFL.value  # a plain string, like every value of a scenario (written as YAML)


@dataclass(frozen=True)
class TrainingSettings:
    """How the agents' model is made: the training run, the architecture, local training."""

    fault: FaultRef
    horizon: float = TRAINING_FIELDS["horizon"].default
    collection: str = TRAINING_FIELDS["collection"].default
    rocof: bool = TRAINING_FIELDS["rocof"].default
    hidden: tuple[int, ...] = TRAINING_FIELDS["hidden"].default
    degree: int = TRAINING_FIELDS["degree"].default
    epochs: int = TRAINING_FIELDS["epochs"].default
    batch_size: int = TRAINING_FIELDS["batch_size"].default
    learning_rate: float = TRAINING_FIELDS["learning_rate"].default
    fedprox_mu: float = TRAINING_FIELDS["fedprox_mu"].default
    faults: tuple[FaultRef, ...] | None = None  # training.faults (two or more); None: training.fault alone
    balance: Balance | None = None  # training.balance; None: every recorded sample
    target: str = TRAINING_FIELDS["target"].default  # training.target: what local training fits

    @property
    def runs(self) -> tuple[FaultRef, ...]:
        """The contingency of each training run, in order (``fault`` alone by default)."""
        return self.faults if self.faults else (self.fault,)

    @property
    def widths(self) -> tuple[int, ...]:
        """Layer widths, input (4 with RoCoF, 3 without) to output (1)."""
        return (4 if self.rocof else 3, *self.hidden, 1)


@dataclass(frozen=True)
class FederationSettings:
    strategy: str = FEDERATION_FIELDS["strategy"].default
    strategy_params: dict = field(default_factory=dict)
    rounds: int = FEDERATION_FIELDS["rounds"].default
    clients: tuple[str, ...] = ()  # generators with an agent, in the case's order
    min_participants: int = 5
    round_timeout_s: float = FEDERATION_FIELDS["round_timeout_s"].default


@dataclass(frozen=True)
class PlantSettings:
    dt: float = PLANT_FIELDS["dt"].default
    horizon: float = PLANT_FIELDS["horizon"].default
    damping: float = PLANT_FIELDS["damping"].default
    alpha: float = PLANT_FIELDS["alpha"].default
    beta: float = PLANT_FIELDS["beta"].default
    activation: str | float = PLANT_FIELDS["activation"].default
    setpoint: str = PLANT_FIELDS["setpoint"].default
    washout_s: float = PLANT_FIELDS["washout_s"].default
    washout_omega_s: float = PLANT_FIELDS["washout_omega_s"].default
    energy_filter: bool = PLANT_FIELDS["energy_filter"].default
    fault_impedance: complex | None = PLANT_FIELDS["fault_impedance"].default
    metrics_window: float = PLANT_FIELDS["metrics_window"].default
    stability_band: float = PLANT_FIELDS["stability_band"].default
    df_tau: float = PLANT_FIELDS["df_tau"].default

    @property
    def n_steps(self) -> int:
        return round(self.horizon / self.dt)


@dataclass(frozen=True)
class EssSettings:
    """The ``ess`` section: a rating for every generator (pu, pu·s, fraction; None = unlimited)
    and per-generator overrides ``{gen: {key: value}}`` of the keys given there."""

    power_limit_pu: float | None = ESS_RATING_FIELDS["power_limit_pu"].default
    energy_pu_s: float | None = ESS_RATING_FIELDS["energy_pu_s"].default
    soc0: float = ESS_RATING_FIELDS["soc0"].default
    per_gen: dict = field(default_factory=dict)

    def rating_of(self, gen: str) -> dict:
        """``{power_limit_pu, energy_pu_s, soc0}`` of ``gen``: the section's, overridden."""
        base = {"power_limit_pu": self.power_limit_pu, "energy_pu_s": self.energy_pu_s, "soc0": self.soc0}
        return {**base, **self.per_gen.get(gen, {})}

    def ratings(self, generators: tuple[str, ...]) -> EssRatings:
        """The arrays the plant applies, in the order of ``generators`` (None -> inf)."""
        rows = [self.rating_of(g) for g in generators]

        def column(key):
            return np.array([np.inf if r[key] is None else float(r[key]) for r in rows])
        return EssRatings(column("power_limit_pu"), column("energy_pu_s"), column("soc0"))

    def to_dict(self) -> dict:
        out = {"power_limit_pu": self.power_limit_pu, "energy_pu_s": self.energy_pu_s, "soc0": self.soc0}
        out.update({g: dict(v) for g, v in self.per_gen.items()})
        return out


@dataclass(frozen=True)
class FaultRef:
    """The scenario's main contingency (hop distances are measured to ``bus``)."""

    name: str | None
    bus: int
    trip: tuple[tuple[int, int], ...]
    t_fault: float
    t_clear: float
    impedance: complex | None


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    seed: int
    plant: PlantSettings
    fault: FaultRef | None
    events: tuple[GridEvent, ...]  # every grid event, sorted by time (the fault's included)
    deployment: dict[str, str] = field(default_factory=dict)  # generator -> mode, every generator of the case
    runtime: RuntimeSettings = RuntimeSettings()
    training: TrainingSettings | None = None  # with federation: the run first makes a model
    federation: FederationSettings | None = None
    network: tuple[LinkFault, ...] = ()  # emulated link faults (testbed.contracts.netem)
    outages: tuple[Outage, ...] = ()  # scripted process outages (testbed.contracts.outages), under testbed up
    case: str = DEFAULT_CASE  # grid.case: a shipped case's name, or the absolute path of a case folder
    generators: tuple[str, ...] = ()  # the case's generators in its order: the columns of every per-generator array
    reference: str = DEFAULT_REFERENCE  # grid.reference: the machine without an agent (the plant drives it)
    ess: EssSettings | None = None  # ESS ratings applied by the plant; None: unlimited (the paper's plant)
    adversaries: tuple[Adversary, ...] = ()  # compromised hosts (testbed.contracts.adversaries)

    @property
    def ess_ratings(self) -> EssRatings | None:
        """The plant's ESS ratings [n_gen] (``plant.ess``), or None without an ``ess`` section."""
        return None if self.ess is None else self.ess.ratings(self.generators)

    @property
    def agents(self) -> tuple[str, ...]:
        """The generators with an agent process: every one but the reference, in the case's order."""
        return tuple(g for g in self.generators if g != self.reference)

    @property
    def reference_index(self) -> int:
        """The reference machine's column in the per-generator arrays."""
        return self.generators.index(self.reference)

    @property
    def machine_damping(self) -> np.ndarray:
        """D_i of every machine [n_gen] (pu power per rad/s): ``plant.damping`` for each."""
        return np.full(len(self.generators), self.plant.damping)

    def training_scenario(self, run: int = 0) -> Scenario:
        """Training run ``run`` (0-based, of ``training.runs``): its fault, the training
        horizon, CPFL at every generator, the ESS unlimited (the ratings are the
        execution's: the labels stay the paper's). With several faults each run is named
        ``<name>_training<run + 1>``."""
        if self.training is None:
            raise ValueError(f"{self.name} has no training section")
        if not 0 <= run < len(self.training.runs):
            raise ValueError(f"{self.name} has {len(self.training.runs)} training run(s), not a run {run}")
        tr, f = self.training, self.training.runs[run]
        events = tuple(contingency_events(FaultSpec(f.bus, f.trip), f.t_fault, f.t_clear, f.impedance))
        plant = replace(self.plant, horizon=tr.horizon)
        name = f"{self.name}_training" + (f"{run + 1}" if tr.faults else "")
        return Scenario(name, f"training run of {self.name}", self.seed, plant, f, events,
                        {g: Mode.CPFL.value for g in self.generators}, replace(self.runtime, fallback=Mode.DPFL.value),
                        case=self.case, generators=self.generators, reference=self.reference)

    @property
    def activation_time(self) -> float:
        """Seconds: the first fault clearing (or 0 without one), or the set time."""
        if self.plant.activation != "clearing":
            return float(self.plant.activation)
        clears = [e.t for e in self.events if e.kind == "clear"]
        return min(clears) if clears else 0.0

    @property
    def activation_step(self) -> int:
        """The step at ``activation_time``: control starts there (and delta* is taken there
        under ``plant.setpoint: activation``)."""
        return step_index(self.activation_time, self.plant.dt)

    def to_dict(self) -> dict:
        """The resolved scenario as plain YAML-able data (what ``scenario.yaml`` holds)."""
        plant = asdict(self.plant)
        plant["fault_impedance"] = _z_out(self.plant.fault_impedance)
        grid: dict[str, Any] = {"case": self.case, "reference": self.reference, "fault": None, "events": []}
        extra = list(self.events)
        if self.fault is not None:
            f = self.fault
            grid["fault"] = _fault_out(f)
            for ev in contingency_events(FaultSpec(f.bus, f.trip), f.t_fault, f.t_clear, f.impedance):
                extra.remove(ev)
        grid["events"] = [_event_out(e) for e in extra]
        out = {"name": self.name, "description": self.description, "seed": self.seed, "plant": plant,
               "grid": grid, "deployment": dict(self.deployment), "runtime": asdict(self.runtime)}
        if self.ess is not None:  # absent without ratings: scenario.yaml stays what it was
            out["ess"] = self.ess.to_dict()
        if self.training is not None:
            tr = asdict(self.training)
            tr["fault"] = _fault_out(self.training.fault)
            if self.training.faults:  # several: the list alone (the first is ``fault``)
                del tr["fault"]
                tr["faults"] = [_fault_out(f) for f in self.training.faults]
            else:
                del tr["faults"]  # the model cache key of a run without them stays what it was
            if self.training.balance is None:
                del tr["balance"]  # likewise
            if self.training.target == TRAINING_FIELDS["target"].default:
                del tr["target"]  # likewise
            tr["hidden"] = list(self.training.hidden)
            fed = asdict(self.federation)
            fed["clients"] = list(self.federation.clients)
            if not fed["strategy_params"]:
                del fed["strategy_params"]  # the model cache key of a run without them stays what it was
            out.update(training=tr, federation=fed)
        if self.network:
            out["network"] = [_link_fault_out(f) for f in self.network]
        if self.outages:
            out["outages"] = [{k: v for k, v in asdict(o).items() if v is not None} for o in self.outages]
        if self.adversaries:
            out["adversaries"] = [a.to_dict() for a in self.adversaries]
        return out


def _link_fault_out(f: LinkFault) -> dict:
    out: dict[str, Any] = {"kind": f.kind}
    if f.kind in FIELD_KINDS:
        out["gen"] = f.link.split("->")[1 if f.kind == "pmu_loss" else 0]
    else:
        out["link"] = f.link
    if f.window is not None:
        out["window"] = list(f.window)
    if f.rounds is not None:
        out["rounds"] = list(f.rounds)
    if f.kind in NEEDS_P:
        out["p"] = f.p
    if f.kind in NEEDS_STEPS:
        out["steps"] = f.steps
    return out


def _fault_out(f: FaultRef) -> dict:
    return {"name": f.name, "bus": f.bus, "trip": [list(p) for p in f.trip], "t_fault": f.t_fault,
            "t_clear": f.t_clear, "impedance": _z_out(f.impedance)}


def _z_out(z: complex | None):
    return None if z is None else [z.real, z.imag]


def _event_out(e: GridEvent) -> dict:
    out: dict[str, Any] = {"t": e.t, "kind": e.kind}
    if e.kind == "fault":
        out.update(bus=e.bus, impedance=_z_out(e.impedance))
    elif e.kind == "clear":
        out["bus"] = e.bus
    else:
        out["lines"] = [list(p) for p in e.lines]
    return out
