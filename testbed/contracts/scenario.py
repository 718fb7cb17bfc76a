"""Scenario files: schema, validation with one line per problem, and the resolved scenario.

A scenario is a YAML mapping; every key is listed in ``SCHEMA`` below with its unit and
default (the README's scenario reference is this table). Validation collects every problem
as ``path: expected ..., found ...`` and never stops at the first one.
"""

from __future__ import annotations

import fnmatch
import functools
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import networkx as nx
import numpy as np
import yaml

from fedgrid.plant.faults import FAULT_LIBRARY, T_CLEAR_S, T_FAULT_S, FaultSpec, GridEvent, contingency_events
from fedgrid.plant.model import GridModel
from fedgrid.plant.network import CASE_FILES, DEFAULT_CASE, SHIPPED_CASES, Case, CaseError, load_case
from fedgrid.plant.powerflow import PowerFlowError
from fedgrid.plant.reduction import Topology
from fedgrid.plant.trajectory import step_index
from fedgrid.server.strategies import REGISTRY as STRATEGIES
from fedgrid.server.strategies import StrategyError
from fedgrid.server.strategies import resolve as resolve_strategy
from fedgrid.testbed.contracts.controllers import CONTROLLERS, FALLBACK_MODES, MODEL_FREE_MODES, MODES, REFERENCE_MODES
from fedgrid.testbed.contracts.netem import FAULT_KINDS, FIELD_KINDS, LinkFault, parse_link
from fedgrid.testbed.contracts.outages import ACTIONS, Outage, outage_processes

INVALID = object()  # returned by a parser when it recorded a problem
DEFAULT_REFERENCE = "G1"  # grid.reference: the machine without an agent (IEEE 39's G1, the external system)


@dataclass(frozen=True)
class Problem:
    path: str
    expected: str
    found: str

    def __str__(self) -> str:
        return f"{self.path}: expected {self.expected}, found {self.found}"


class ScenarioError(ValueError):
    """The scenario has problems; ``problems`` lists them all."""

    def __init__(self, problems: list[Problem], source: str = "scenario"):
        self.problems = problems
        self.source = source
        super().__init__("\n".join(f"{source}: {p}" for p in problems))


def describe(value: Any) -> str:
    """How a found value reads in an error message."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return f"'{value}' (text)" if len(value) < 40 else f"'{value[:37]}...' (text)"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


# ---------------------------------------------------------------------------------------------
# Value parsers: (value, path, problems) -> parsed value or INVALID.

Parser = Callable[[Any, str, list], Any]


def number(lo: float | None = None, lo_open: bool = False, hi: float | None = None, what: str = "a number") -> Parser:
    def parse(v, path, problems):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        if lo is not None and (v <= lo if lo_open else v < lo):
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        if hi is not None and v > hi:
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        return float(v)
    return parse


def integer(lo: int = 0, what: str = "a non-negative integer") -> Parser:
    def parse(v, path, problems):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        return int(v)
    return parse


def text(v, path, problems):
    if not isinstance(v, str) or not v.strip():
        problems.append(Problem(path, "non-empty text", describe(v)))
        return INVALID
    return v


def any_text(v, path, problems):
    if not isinstance(v, str):
        problems.append(Problem(path, "text", describe(v)))
        return INVALID
    return v


def boolean(v, path, problems):
    if not isinstance(v, bool):
        problems.append(Problem(path, "true or false", describe(v)))
        return INVALID
    return v


def widths(v, path, problems):
    if not (isinstance(v, list) and v and all(isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= 1024 for w in v)):
        problems.append(Problem(path, "a non-empty list of layer widths (integers 1..1024)", describe(v)))
        return INVALID
    return tuple(v)


def generators(v, path, problems):
    """A non-empty list of distinct generator names (that each has an agent is checked
    against the case, see ``_parse_learning``)."""
    ok = isinstance(v, list) and v and all(isinstance(g, str) for g in v) and len(set(v)) == len(v)
    if not ok:
        problems.append(Problem(path, "a non-empty list of distinct generators with an agent", describe(v)))
        return INVALID
    return tuple(v)


def span(names) -> str:
    """``G2..G10``: how a run of generator names reads in messages (the first and the last)."""
    names = list(names)
    return names[0] if len(names) == 1 else f"{names[0]}..{names[-1]}"


def strategy_name(v, path, problems):
    """A registry name, or ``module:Class`` naming a Strategy subclass (imported to check)."""
    if isinstance(v, str):
        try:
            resolve_strategy(v)
            return v
        except StrategyError as exc:
            problems.append(Problem(path, str(exc), describe(v)))
            return INVALID
    problems.append(Problem(path, f"one of {', '.join(STRATEGIES)}, or module:Class", describe(v)))
    return INVALID


def strategy_params(cls, raw, path: str, problems: list) -> dict[str, float] | None:
    """``federation.strategy_params`` against the parameters ``cls`` declares."""
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        problems.append(Problem(path, "a mapping of parameter names to numbers", describe(raw)))
        return None
    out = {}
    for key, value in raw.items():
        if key not in cls.parameters:
            problems.append(Problem(_join(path, key), f"a parameter of {cls.__name__} (known: "
                                    + (", ".join(cls.parameters) or "none") + ")", "an unknown key"))
            continue
        lo = cls.parameters[key].lo
        out[key] = number(lo, what=f"a number >= {lo:g}" if lo is not None else "a number")(value, _join(path, key), problems)
    return None if INVALID in out.values() else out


def choice(*options: str) -> Parser:
    def parse(v, path, problems):
        if v not in options:
            problems.append(Problem(path, "one of " + " | ".join(options), describe(v)))
            return INVALID
        return v
    return parse


def interval(lo: float, what: str, integral: bool = False) -> Parser:
    """``[a, b]`` with lo <= a < b (``integral``: whole numbers, a <= b)."""
    def parse(v, path, problems):
        kinds = (int,) if integral else (int, float)
        ok = (isinstance(v, list) and len(v) == 2 and all(isinstance(x, kinds) and not isinstance(x, bool)
                                                         and math.isfinite(x) for x in v))
        if not ok or v[0] < lo or (v[0] > v[1] if integral else v[0] >= v[1]):
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        return (int(v[0]), int(v[1])) if integral else (float(v[0]), float(v[1]))
    return parse


def activation(v, path, problems):
    if v == "clearing":
        return v
    return number(lo=0.0, what="'clearing' or a time >= 0 in seconds")(v, path, problems)


def impedance(v, path, problems):
    """Fault impedance as [r, x] in pu, or null for a bolted fault."""
    if v is None:
        return None
    ok = (
        isinstance(v, list) and len(v) == 2
        and all(not isinstance(p, bool) and isinstance(p, (int, float)) and math.isfinite(p) for p in v)
    )
    if not ok or v[0] < 0 or (v[0] == 0 and v[1] == 0):
        problems.append(Problem(path, "null (bolted) or [r, x] in pu with r >= 0, not both 0", describe(v)))
        return INVALID
    return complex(v[0], v[1])


def bus_number(case: Case) -> Parser:
    def parse(v, path, problems):
        if isinstance(v, bool) or not isinstance(v, int) or v not in case.bus_index:
            problems.append(Problem(path, f"a bus number of the case (1..{case.n_bus})", describe(v)))
            return INVALID
        return v
    return parse


def line_pair(case: Case) -> Parser:
    def parse(v, path, problems):
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(b, int) and not isinstance(b, bool) for b in v)):
            problems.append(Problem(path, "a line as [from_bus, to_bus]", describe(v)))
            return INVALID
        if frozenset(v) not in case.branch_index:
            problems.append(Problem(path, "a line or transformer of the case", f"[{v[0]}, {v[1]}], which does not exist"))
            return INVALID
        return (v[0], v[1])
    return parse


def line_list(case: Case) -> Parser:
    def parse(v, path, problems):
        if not isinstance(v, list) or not v:
            problems.append(Problem(path, "a non-empty list of lines [from_bus, to_bus]", describe(v)))
            return INVALID
        out = [line_pair(case)(item, f"{path}[{i}]", problems) for i, item in enumerate(v)]
        return INVALID if INVALID in out else tuple(out)
    return parse


@dataclass(frozen=True)
class Field:
    parse: Parser
    default: Any  # REQUIRED for required keys
    unit: str
    doc: str


REQUIRED = object()


def parse_mapping(raw: Any, path: str, fields: dict[str, Field], problems: list) -> dict | None:
    """Check a mapping against ``fields``: unknown keys, missing keys, each value."""
    if not isinstance(raw, dict):
        problems.append(Problem(path or "(top level)", "a mapping", describe(raw)))
        return None
    out = {}
    for key in raw:
        if key not in fields:
            problems.append(Problem(_join(path, key), "no such key (known: " + ", ".join(fields) + ")", "an unknown key"))
    for key, f in fields.items():
        if key in raw:
            out[key] = f.parse(raw[key], _join(path, key), problems)
        elif f.default is REQUIRED:
            problems.append(Problem(_join(path, key), "a value (required)", "nothing"))
            out[key] = INVALID
        else:
            out[key] = f.default
    return out


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


# ---------------------------------------------------------------------------------------------
# The schema.

PLANT_FIELDS = {
    "dt": Field(number(0.0, lo_open=True, hi=1.0, what="a step in seconds, 0 < dt <= 1"), 0.01, "s", "integration step and PMU sampling interval"),
    "horizon": Field(number(0.0, lo_open=True, what="a positive duration in seconds"), 300.0, "s", "simulated duration"),
    "damping": Field(number(0.0, what="a damping D >= 0"), 0.1, "pu power per rad/s", "D_i of every machine"),
    "alpha": Field(number(0.0, what="a gain >= 0"), 0.5, "pu power per rad/s", "frequency gain of P_d"),
    "beta": Field(number(0.0, what="a gain >= 0"), 0.005, "pu power per rad", "phase gain of P_d"),
    "activation": Field(activation, "clearing", "s", "when control starts: 'clearing' (first fault clearing) or a time"),
    "setpoint": Field(choice("activation", "pre_fault"), "activation", "", "delta*: the rotor angle at activation, or the pre-fault angle"),
    "fault_impedance": Field(impedance, None, "pu", "default fault impedance [r, x]; null = bolted"),
    "metrics_window": Field(number(0.0, lo_open=True, what="a positive duration in seconds"), 300.0, "s", "metrics use t in [0, min(window, horizon)]"),
    "stability_band": Field(number(0.0, lo_open=True, what="a positive speed deviation in rad/s"), 0.01, "rad/s", "settled when |omega| stays within it"),
    "df_tau": Field(number(0.0, lo_open=True, what="a positive time constant in seconds"), 0.5, "s", "low-pass time constant of the RoCoF used by DF"),
}


RUNTIME_FIELDS = {
    "clock": Field(choice("lockstep", "realtime"), "lockstep", "", "lockstep: the plant waits for every action; realtime: paced to the wall clock"),
    "speed": Field(number(0.0, lo_open=True, what="a positive speed factor"), 1.0, "sim s per wall s", "pace of the realtime clock"),
    "step_deadline_s": Field(number(0.0, lo_open=True, what="a positive wall time in seconds"), 2.0, "wall s", "the plant waits at most this long for an agent's action"),
    "command_deadline_s": Field(number(0.0, lo_open=True, what="a positive wall time in seconds"), 0.5, "wall s", "an agent waits at most this long for the center's command"),
    "start_timeout_s": Field(number(0.0, lo_open=True, what="a positive wall time in seconds"), 30.0, "wall s", "every process must be ready within this"),
    "fallback": Field(choice(*FALLBACK_MODES), None, "", "what an agent does without the center's command: " + " | ".join(FALLBACK_MODES) + " (nn: the learned model); default nn when the scenario trains a model, else dpfl"),
}


def fault_fields(case: Case) -> dict[str, Field]:
    return {
        # null: no library fault (as a resolved scenario writes a fault given by bus and trip)
        "name": Field(lambda v, p, pr: None if v is None else choice(*FAULT_LIBRARY)(v, p, pr), None, "",
                      "library fault F1..F5 (gives bus and trip)"),
        "bus": Field(bus_number(case), None, "", "faulted bus (required without name)"),
        "trip": Field(line_list(case), None, "", "lines tripped at clearing (required without name)"),
        "t_fault": Field(number(0.0, what="a time >= 0 in seconds"), T_FAULT_S, "s", "fault inception"),
        "t_clear": Field(number(0.0, what="a time >= 0 in seconds"), T_CLEAR_S, "s", "clearing by the trip"),
        "impedance": Field(impedance, "plant", "pu", "[r, x]; default plant.fault_impedance"),
    }


EVENT_KINDS = ("fault", "clear", "trip")


def event_fields(case: Case, kind: str) -> dict[str, Field]:
    base = {
        "t": Field(number(0.0, what="a time >= 0 in seconds"), REQUIRED, "s", "when"),
        "kind": Field(choice(*EVENT_KINDS), REQUIRED, "", "fault | clear | trip"),
    }
    if kind == "fault":
        base["bus"] = Field(bus_number(case), REQUIRED, "", "faulted bus")
        base["impedance"] = Field(impedance, "plant", "pu", "[r, x]; default plant.fault_impedance")
    elif kind == "clear":
        base["bus"] = Field(bus_number(case), None, "", "which fault; null = all")
    elif kind == "trip":
        base["lines"] = Field(line_list(case), REQUIRED, "", "lines to open")
    return base


TRAINING_FIELDS = {
    "fault": Field(lambda v, p, pr: v, "F1", "", "the training contingency, as grid.fault (a library name or a mapping)"),
    "horizon": Field(number(0.0, lo_open=True, what="a positive duration in seconds"), 1000.0, "s", "simulated duration of the training run (CPFL at every generator)"),
    "collection": Field(choice("block", "lockstep"), "block", "", "block: the plant simulates the training run offline and streams it in blocks (fast); lockstep: the center's commands drive it step by step through the agents"),
    "rocof": Field(boolean, True, "", "RoCoF in the features (input width 4) or not (3)"),
    "hidden": Field(widths, (32, 16), "", "hidden layer widths of the ChebyKAN"),
    "degree": Field(integer(1, "an integer >= 1"), 4, "", "Chebyshev degree of every layer"),
    "epochs": Field(integer(1, "an integer >= 1"), 1, "", "local epochs per round"),
    "batch_size": Field(integer(1, "an integer >= 1"), 256, "samples", "local mini-batch size"),
    "learning_rate": Field(number(0.0, lo_open=True, what="a positive step size"), 1e-3, "", "Adam step size"),
    "fedprox_mu": Field(number(0.0, what="a weight >= 0"), 0.0, "", "FedProx proximal term (mu/2)||theta - theta_G||^2; 0 = off"),
}

FEDERATION_FIELDS = {
    "strategy": Field(strategy_name, "iiwfedavg", "", "aggregation: " + "; ".join(f"{n}: {c.summary}" for n, c in STRATEGIES.items())
                      + "; or a user's class as module:Class"),
    "strategy_params": Field(lambda v, p, pr: v, None, "", "the strategy's declared parameters (name: number), defaults for those not given"),
    "rounds": Field(integer(1, "an integer >= 1"), 20, "", "federated rounds"),
    "clients": Field(generators, None, "", "the generators that take part (default: every one with an agent, "
                     "G2..G10 on IEEE 39)"),
    "min_participants": Field(integer(1, "an integer >= 1"), None, "", "a round closes at its timeout only with this many updates (default: a majority of clients)"),
    "round_timeout_s": Field(number(0.0, lo_open=True, what="a positive wall time in seconds"), 120.0, "wall s", "how long a round waits for missing updates"),
}


NETWORK_FIELDS = {
    "kind": Field(choice(*FAULT_KINDS), REQUIRED, "", "link_down | loss | latency | jitter | duplicate | reorder (WAN links); pmu_loss | actuator_loss (a generator's field wiring)"),
    "link": Field(text, None, "", "WAN kinds: 'A<->B' (both ways) or 'A->B'; A, B among the generators (G1..G10 on IEEE 39), center, aggregator, shell wildcards allowed ('*<->aggregator')"),
    "gen": Field(text, None, "", "field kinds: the generator(s) with an agent (G2..G10 on IEEE 39) or a wildcard"),
    "window": Field(interval(0.0, "[t0, t1] in simulated seconds, 0 <= t0 < t1"), None, "s", "active for t0 <= t < t1 of the execution (links to the center, the PMUs, field wiring)"),
    "rounds": Field(interval(1, "[r0, r1], whole rounds, 1 <= r0 <= r1", integral=True), None, "rounds", "active in rounds r0..r1 of the training (links to the aggregator)"),
    "p": Field(number(0.0, hi=1.0, what="a probability, 0 <= p <= 1"), None, "", "probability per message (loss, duplicate, reorder, pmu_loss, actuator_loss)"),
    "steps": Field(integer(1, "a whole number of steps >= 1"), None, "steps", "latency: every message this many steps late; jitter: 0..steps late, uniform"),
    "ms": Field(number(0.0, lo_open=True, what="a positive time in milliseconds"), None, "wall ms", "latency, jitter under runtime.clock realtime, instead of steps: whole steps of dt / speed wall time each, rounded up"),
}
NEEDS_P = ("loss", "duplicate", "reorder") + FIELD_KINDS
NEEDS_STEPS = ("latency", "jitter")

OUTAGE_FIELDS = {
    "process": Field(text, REQUIRED, "", "center | aggregator | agent/<Gi> of a generator with an agent (agent/G2 .. agent/G10 on IEEE 39; the plant is the clock: it cannot be taken down)"),
    "action": Field(choice(*ACTIONS), REQUIRED, "", "kill: SIGKILL, then a restart; pause: SIGSTOP, then SIGCONT (a hung host)"),
    "at": Field(number(0.0, what="a time >= 0 in seconds"), None, "s", "simulated time of the outage in the execution"),
    "after_round": Field(integer(1, "a round >= 1"), None, "rounds", "training: the outage begins once this many rounds are complete"),
    "back_at": Field(number(0.0, what="a time >= 0 in seconds"), None, "s", "simulated time it comes back (with at)"),
    "back_after_s": Field(number(0.0, lo_open=True, what="a positive wall time in seconds"), None, "wall s", "it comes back this long after the outage began; neither back_at nor this: it stays down"),
}


def deployment_fields(generators: tuple[str, ...], reference: str) -> dict[str, Field]:
    """``default`` and one key per generator of the case: the reference machine first
    (``grid.reference``, G1 on IEEE 39), then the others in the case's order."""
    modes = choice(*MODES)  # a mode that needs a model needs a training section: see parse_scenario
    fields = {"default": Field(modes, "cpfl", "", "mode of the generators with an agent not listed (G2..G10 on IEEE 39)")}
    fields[reference] = Field(choice(*REFERENCE_MODES), "cpfl", "", "the reference machine keeps CPFL ('conventional') unless set; it has no agent, so no 'nn'")
    for g in (g for g in generators if g != reference):
        fields[g] = Field(modes, None, "", "default: deployment.default")
    return fields


# The settings below take their defaults from the schema tables above (written once there);
# a default that depends on other keys (runtime.fallback, federation.min_participants) is
# resolved by parse_scenario, and the dataclass holds the value without those keys.

@dataclass(frozen=True)
class RuntimeSettings:
    clock: str = RUNTIME_FIELDS["clock"].default
    speed: float = RUNTIME_FIELDS["speed"].default
    step_deadline_s: float = RUNTIME_FIELDS["step_deadline_s"].default
    command_deadline_s: float = RUNTIME_FIELDS["command_deadline_s"].default
    start_timeout_s: float = RUNTIME_FIELDS["start_timeout_s"].default
    fallback: str = "dpfl"


@dataclass(frozen=True)
class TrainingSettings:
    """How the agents' model is made: the training run, the architecture, local training."""

    fault: "FaultRef"
    horizon: float = TRAINING_FIELDS["horizon"].default
    collection: str = TRAINING_FIELDS["collection"].default
    rocof: bool = TRAINING_FIELDS["rocof"].default
    hidden: tuple[int, ...] = TRAINING_FIELDS["hidden"].default
    degree: int = TRAINING_FIELDS["degree"].default
    epochs: int = TRAINING_FIELDS["epochs"].default
    batch_size: int = TRAINING_FIELDS["batch_size"].default
    learning_rate: float = TRAINING_FIELDS["learning_rate"].default
    fedprox_mu: float = TRAINING_FIELDS["fedprox_mu"].default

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


# ---------------------------------------------------------------------------------------------
# The resolved scenario.

@dataclass(frozen=True)
class PlantSettings:
    dt: float = PLANT_FIELDS["dt"].default
    horizon: float = PLANT_FIELDS["horizon"].default
    damping: float = PLANT_FIELDS["damping"].default
    alpha: float = PLANT_FIELDS["alpha"].default
    beta: float = PLANT_FIELDS["beta"].default
    activation: str | float = PLANT_FIELDS["activation"].default
    setpoint: str = PLANT_FIELDS["setpoint"].default
    fault_impedance: complex | None = PLANT_FIELDS["fault_impedance"].default
    metrics_window: float = PLANT_FIELDS["metrics_window"].default
    stability_band: float = PLANT_FIELDS["stability_band"].default
    df_tau: float = PLANT_FIELDS["df_tau"].default

    @property
    def n_steps(self) -> int:
        return int(round(self.horizon / self.dt))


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

    def training_scenario(self) -> "Scenario":
        """The training run: the training fault, its horizon, CPFL at every generator."""
        if self.training is None:
            raise ValueError(f"{self.name} has no training section")
        tr, f = self.training, self.training.fault
        events = tuple(contingency_events(FaultSpec(f.bus, f.trip), f.t_fault, f.t_clear, f.impedance))
        plant = replace(self.plant, horizon=tr.horizon)
        return Scenario(f"{self.name}_training", f"training run of {self.name}", self.seed, plant, f, events,
                        {g: "cpfl" for g in self.generators}, replace(self.runtime, fallback="dpfl"),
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
        if self.training is not None:
            tr = asdict(self.training)
            tr["fault"] = _fault_out(self.training.fault)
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


def _fault_out(f: "FaultRef") -> dict:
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


# ---------------------------------------------------------------------------------------------
# Parsing.

class _UniqueKeyLoader(yaml.SafeLoader):
    pass


def _mapping_no_duplicates(loader, node, deep=False):
    keys = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in keys:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        keys.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_no_duplicates)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises ScenarioError listing every problem. A
    relative ``grid.case`` is a folder relative to the file's own folder."""
    path = Path(path)
    try:
        raw = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)
    except OSError as exc:
        raise ScenarioError([Problem("(file)", "a readable scenario file", str(exc))], str(path)) from None
    except yaml.YAMLError as exc:
        raise ScenarioError([Problem("(file)", "valid YAML", " ".join(str(exc).split()))], str(path)) from None
    return parse_scenario(raw, source=str(path), base=path.parent)


def parse_scenario(raw: Any, source: str = "scenario", base: Path | None = None) -> Scenario:
    """Validate already-loaded scenario data; raises ScenarioError listing every problem. A
    relative ``grid.case`` is a folder relative to ``base`` (default: the working directory).
    ``grid.case`` and ``grid.reference`` are checked first (the case names the buses, lines and
    generators everything else refers to); a problem with either is reported alone."""
    problems: list[Problem] = []
    top = parse_mapping(raw, "", {
        "name": Field(text, REQUIRED, "", "scenario name, used in the run directory name"),
        "description": Field(any_text, "", "", "free text"),
        "seed": Field(integer(), 0, "", "seed of every random choice"),
        "plant": Field(lambda v, p, pr: v, {}, "", "plant settings"),
        "grid": Field(lambda v, p, pr: v, {}, "", "grid events"),
        "deployment": Field(lambda v, p, pr: v, {}, "", "control mode per generator"),
        "runtime": Field(lambda v, p, pr: v, {}, "", "how the processes run"),
        "training": Field(lambda v, p, pr: v, None, "", "make a learned model first (see TRAINING_FIELDS)"),
        "federation": Field(lambda v, p, pr: v, None, "", "federated rounds (see FEDERATION_FIELDS)"),
        "network": Field(lambda v, p, pr: v, [], "", "emulated link faults (see NETWORK_FIELDS)"),
        "outages": Field(lambda v, p, pr: v, [], "", "scripted process outages under testbed up (see OUTAGE_FIELDS)"),
    }, problems)
    if top is None:
        raise ScenarioError(problems, source)
    case_name, case, reference = _parse_case(top["grid"], base, problems)
    if case is None:
        raise ScenarioError(problems, source)
    gens = case.gen_names
    agents = tuple(g for g in gens if g != reference)
    plant_raw = parse_mapping(top["plant"], "plant", PLANT_FIELDS, problems)
    plant = _build_plant(plant_raw, problems)
    fault, events = _parse_grid(top["grid"], case, plant, problems)
    deployment = _parse_deployment(top["deployment"], gens, reference, problems)
    runtime = parse_mapping(top["runtime"], "runtime", RUNTIME_FIELDS, problems)
    training, federation = _parse_learning(top["training"], top["federation"], case, agents, plant, problems)
    if plant is not None and events is not None:
        _check_timeline(plant, events, case, problems)
    if training is None:
        for key, mode in (top["deployment"] if isinstance(top["deployment"], dict) else {}).items():
            if isinstance(mode, str) and mode in CONTROLLERS and CONTROLLERS[mode].needs_model:
                problems.append(Problem(f"deployment.{key}", " | ".join(MODEL_FREE_MODES) + f" ('{mode}' deploys the learned model: add a training section)", describe(mode)))
        fallback = runtime["fallback"] if runtime is not None else None
        if isinstance(fallback, str) and fallback in CONTROLLERS and CONTROLLERS[fallback].needs_model:
            problems.append(Problem("runtime.fallback", " | ".join(m for m in FALLBACK_MODES if m in MODEL_FREE_MODES) + f" ('{fallback}' needs a training section)", describe(fallback)))
    network = _parse_network(top["network"], plant, runtime, federation, gens, agents, problems)
    outages = _parse_outages(top["outages"], plant, federation, agents, problems)
    if problems:
        raise ScenarioError(problems, source)
    if runtime["fallback"] is None:
        runtime["fallback"] = "nn" if training is not None else "dpfl"
    return Scenario(top["name"], top["description"], top["seed"], plant, fault, tuple(ev for ev, _ in events),
                    deployment, RuntimeSettings(**runtime), training, federation, network, outages, case_name, gens,
                    reference)


def grid_model(scenario: Scenario) -> GridModel:
    """The grid model of the scenario's case (``grid.case``): the one place where shells,
    runs and tools load the network they simulate."""
    return GridModel.load(scenario.case)


def check_model(scenario: Scenario, model: GridModel) -> None:
    """ValueError unless ``model`` is a model of the scenario's case (its generators, in order)."""
    if model.case.gen_names != scenario.generators:
        raise ValueError(f"the grid model's generators {', '.join(model.case.gen_names)} are not those of "
                         f"{scenario.name}'s case {scenario.case} ({', '.join(scenario.generators)})")


CASE_EXPECTED = (" or ".join(f"'{n}'" for n in SHIPPED_CASES) + " or a case folder with " + ", ".join(CASE_FILES)
                 + " (as plant/data/ieee39/)")


def _case_path(v: str, base: Path | None) -> str:
    """A shipped case's name as it is; a folder as an absolute path (relative to ``base``)."""
    if v in SHIPPED_CASES:
        return v
    p = Path(v).expanduser()
    return str((p if p.is_absolute() else Path(base if base is not None else Path.cwd()) / p).resolve())


@functools.lru_cache(maxsize=None)
def _shipped_case(name: str) -> Case:
    """A shipped case, read once per process (validation only reads it)."""
    return load_case(name)


def _parse_case(raw: Any, base: Path | None, problems: list) -> tuple[str | None, Case | None, str | None]:
    """``grid.case`` (loaded, and for a user's case its power flow and network reduction
    tried) and ``grid.reference`` (a generator of it): (case name or path, case, reference),
    the case None after a problem."""
    grid = raw if isinstance(raw, dict) else {}
    v = grid.get("case", DEFAULT_CASE)
    if not isinstance(v, str) or not v.strip():
        problems.append(Problem("grid.case", CASE_EXPECTED, describe(v)))
        return None, None, None
    try:
        name = _case_path(v, base)
        case = _shipped_case(name) if name in SHIPPED_CASES else load_case(name)
    except (CaseError, OSError, ValueError, RuntimeError) as exc:
        problems.append(Problem("grid.case", CASE_EXPECTED, f"{describe(v)}: " + " ".join(str(exc).split())))
        return None, None, None
    if case.n_gen < 2:
        problems.append(Problem("grid.case", "a case with two generators or more (the reference and one with an agent)",
                                f"{describe(v)} with {case.n_gen}"))
        return None, None, None
    if name not in SHIPPED_CASES:  # a user's case: the operating point and the reduced network must exist
        try:
            c_mat, s_mat = GridModel.from_case(case).coupling(Topology())
            if not (np.all(np.isfinite(c_mat)) and np.all(np.isfinite(s_mat))):
                raise ArithmeticError("the reduced network is not finite")
        except (PowerFlowError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            problems.append(Problem("grid.case", "a case whose power flow converges and whose network reduces to its "
                                    "machines", f"{describe(v)}: " + " ".join(str(exc).split())))
            return None, None, None
    reference = grid.get("reference", DEFAULT_REFERENCE)
    if not isinstance(reference, str) or reference not in case.gen_names:
        problems.append(Problem("grid.reference", f"a generator of the case ({', '.join(case.gen_names)})",
                                describe(reference)))
        return None, None, None
    return name, case, reference


def _entries(raw: Any, section: str, fields: dict[str, Field], problems: list):
    """(path, values) of each well-formed mapping of a list section (the others are problems)."""
    if not isinstance(raw, list):
        problems.append(Problem(section, "a list", describe(raw)))
        return
    for i, item in enumerate(raw):
        path = f"{section}[{i}]"
        values = parse_mapping(item, path, fields, problems)
        if values is not None and INVALID not in values.values():
            yield path, values


def _endpoint_problem(side: str, endpoints: tuple[str, ...]) -> bool:
    return side == "plant" or not any(fnmatch.fnmatchcase(e, side) for e in endpoints)


def latency_steps(ms: float, dt: float, speed: float) -> int:
    """A wall-time delay (ms) under the realtime clock as whole steps: each step lasts
    ``dt / speed`` wall seconds, and a message that misses a step's slot waits for the next."""
    return max(1, math.ceil(ms * 1e-3 * speed / dt - 1e-9))


def _parse_network(raw: Any, plant: PlantSettings | None, runtime: dict | None, fed: FederationSettings | None,
                   gens: tuple[str, ...], agents: tuple[str, ...], problems: list) -> tuple:
    endpoints = tuple(gens) + ("center", "aggregator")
    out = []
    for path, f in _entries(raw, "network", NETWORK_FIELDS, problems):
        kind = f["kind"]
        n = len(problems)
        field_kind = kind in FIELD_KINDS
        if field_kind:
            if f["link"] is not None:
                problems.append(Problem(f"{path}.link", f"nothing ({kind} acts on a generator's field wiring: name it with gen)", describe(f["link"])))
            if f["gen"] is None or _endpoint_problem(f["gen"], endpoints) or f["gen"] in ("center", "aggregator"):
                problems.append(Problem(f"{path}.gen", f"a generator {span(agents)} or a wildcard over them",
                                        describe(f["gen"])))
            link = f"plant->{f['gen']}" if kind == "pmu_loss" else f"{f['gen']}->plant"
        else:
            parsed = parse_link(f["link"]) if isinstance(f["link"], str) else None
            if f["gen"] is not None:
                problems.append(Problem(f"{path}.gen", f"nothing ({kind} acts on a WAN link: name it with link)", describe(f["gen"])))
            if parsed is None or any(_endpoint_problem(side, endpoints) for side in parsed[:2]):
                problems.append(Problem(f"{path}.link", f"'A<->B' or 'A->B' with A, B among {span(gens)}, center, "
                                        "aggregator (wildcards allowed)", describe(f["link"])))
                continue
            link = f["link"]
            fl = "aggregator" in parsed[:2]
            if fl and f["window"] is not None:
                problems.append(Problem(f"{path}.window", "rounds (links to the aggregator act in training rounds)", describe(list(f["window"]))))
            if not fl and f["rounds"] is not None:
                problems.append(Problem(f"{path}.rounds", "a window (control links act in simulated seconds)", describe(list(f["rounds"]))))
            if fl and kind in ("latency", "jitter", "reorder"):
                problems.append(Problem(f"{path}.kind", "link_down | loss | duplicate on a link to the aggregator (rounds are not time-stepped, so latency is not modelled there)", describe(kind)))
        if field_kind and f["rounds"] is not None:
            problems.append(Problem(f"{path}.rounds", "a window (the field wiring acts in simulated seconds)", describe(list(f["rounds"]))))
        if (f["p"] is None) == (kind in NEEDS_P):
            problems.append(Problem(f"{path}.p", f"a probability (required for {', '.join(NEEDS_P)}, not allowed otherwise)", describe(f["p"])))
        steps = f["steps"]
        if f["ms"] is not None:
            if kind not in NEEDS_STEPS or steps is not None:
                problems.append(Problem(f"{path}.ms", "nothing (ms replaces steps for latency and jitter)", describe(f["ms"])))
            elif runtime is None or runtime["clock"] != "realtime":
                problems.append(Problem(f"{path}.ms", "steps (ms is wall time: it needs runtime.clock realtime)", describe(f["ms"])))
            elif plant is not None:
                steps = latency_steps(f["ms"], plant.dt, runtime["speed"])
        elif (steps is None) == (kind in NEEDS_STEPS):
            problems.append(Problem(f"{path}.steps", "a number of steps or ms (required for latency and jitter, not allowed otherwise)", describe(steps)))
        if f["rounds"] is not None and fed is not None and f["rounds"][0] > fed.rounds:
            problems.append(Problem(f"{path}.rounds", f"rounds within federation.rounds ({fed.rounds})", describe(list(f["rounds"]))))
        if f["window"] is not None and plant is not None and f["window"][0] >= plant.horizon:
            problems.append(Problem(f"{path}.window", f"a window that starts before the horizon ({plant.horizon:g} s)", describe(list(f["window"]))))
        if len(problems) == n:
            out.append(LinkFault(kind, link, f["window"], f["rounds"], 1.0 if f["p"] is None else f["p"], steps or 0))
    return tuple(out)


def _parse_outages(raw: Any, plant: PlantSettings | None, fed: FederationSettings | None, agents: tuple[str, ...],
                   problems: list) -> tuple:
    out = []
    processes = outage_processes(agents)
    for path, o in _entries(raw, "outages", OUTAGE_FIELDS, problems):
        n = len(problems)
        if o["process"] not in processes:
            problems.append(Problem(f"{path}.process", "one of " + " | ".join(processes), describe(o["process"])))
            continue
        if (o["at"] is None) == (o["after_round"] is None):
            problems.append(Problem(path, "exactly one of at (simulated s, execution) and after_round (training)", "both" if o["at"] is not None else "neither"))
        if o["back_at"] is not None and o["back_after_s"] is not None:
            problems.append(Problem(f"{path}.back_at", "one of back_at and back_after_s", "both"))
        if o["after_round"] is not None:
            if fed is None:
                problems.append(Problem(f"{path}.after_round", "a scenario with federated training", describe(o["after_round"])))
            elif o["after_round"] >= fed.rounds:
                problems.append(Problem(f"{path}.after_round", f"a round before the last ({fed.rounds})", describe(o["after_round"])))
            if o["process"] == "center":
                problems.append(Problem(f"{path}.process", "aggregator or an agent (the center takes no part in training)", "center"))
            if o["back_at"] is not None:
                problems.append(Problem(f"{path}.back_at", "back_after_s (training has no simulated time)", describe(o["back_at"])))
            if o["process"] == "aggregator" and o["action"] == "kill" and o["back_after_s"] is None:
                problems.append(Problem(f"{path}.back_after_s", "a delay (training cannot finish without its aggregator)", "nothing"))
        if o["at"] is not None and plant is not None and o["at"] >= plant.horizon:
            problems.append(Problem(f"{path}.at", f"a time before the horizon ({plant.horizon:g} s)", describe(o["at"])))
        if o["back_at"] is not None and o["at"] is not None and o["back_at"] <= o["at"]:
            problems.append(Problem(f"{path}.back_at", f"a time after at ({o['at']:g} s)", describe(o["back_at"])))
        if len(problems) == n:
            out.append(Outage(**o))
    return tuple(out)


def _parse_learning(tr_raw: Any, fed_raw: Any, case: Case, agents: tuple[str, ...], plant: PlantSettings | None,
                    problems: list):
    """The training and federation sections (both or neither); the clients are generators
    with an agent (``agents``, default all of them), in the case's order."""
    if tr_raw is None and fed_raw is None:
        return None, None
    if tr_raw is None:
        problems.append(Problem("training", "a training section (federation needs one)", "nothing"))
        return None, None
    tr = parse_mapping(tr_raw, "training", TRAINING_FIELDS, problems)
    fed = parse_mapping({} if fed_raw is None else fed_raw, "federation", FEDERATION_FIELDS, problems)
    if tr is None or fed is None or INVALID in tr.values() or INVALID in fed.values():
        return None, None
    default_z = plant.fault_impedance if plant is not None else None
    fault = _parse_fault(tr["fault"], "training.fault", case, default_z, problems)
    if plant is not None:
        steps = tr["horizon"] / plant.dt
        if abs(steps - round(steps)) > 1e-6:
            problems.append(Problem("training.horizon", f"a whole number of steps of dt = {plant.dt:g} s", describe(tr["horizon"])))
        elif fault is not None:
            for name, t in (("t_fault", fault.t_fault), ("t_clear", fault.t_clear)):
                if abs(t / plant.dt - round(t / plant.dt)) > 1e-6 or t >= tr["horizon"]:
                    problems.append(Problem(f"training.fault.{name}", f"a time on a step boundary before training.horizon ({tr['horizon']:g} s)", describe(t)))
    fed["strategy_params"] = strategy_params(resolve_strategy(fed["strategy"]), fed["strategy_params"],
                                             "federation.strategy_params", problems)
    if fed["clients"] is None:
        fed["clients"] = tuple(agents)
    elif not set(fed["clients"]) <= set(agents):
        problems.append(Problem("federation.clients", f"a non-empty list of distinct generators among {span(agents)} "
                                "(those with an agent)", describe(list(fed["clients"]))))
        return None, None
    fed["clients"] = tuple(g for g in agents if g in fed["clients"])
    n = len(fed["clients"])
    if fed["min_participants"] is None:
        fed["min_participants"] = n // 2 + 1
    elif fed["min_participants"] > n:
        problems.append(Problem("federation.min_participants", f"at most the number of clients ({n})", describe(fed["min_participants"])))
    if fault is None or problems:
        return None, None
    return TrainingSettings(**{**tr, "fault": fault}), FederationSettings(**fed)


def _parse_fault(raw: Any, path: str, case: Case, default_z: complex | None, problems: list) -> "FaultRef | None":
    """A contingency: a library name, or a mapping of FAULT_FIELDS."""
    f_raw = {"name": raw} if isinstance(raw, str) else raw
    f = parse_mapping(f_raw, path, fault_fields(case), problems)
    if f is None or INVALID in f.values():
        return None
    spec = FAULT_LIBRARY.get(f["name"])
    bus = f["bus"] if f["bus"] is not None else (spec.bus if spec else None)
    trip = f["trip"] if f["trip"] is not None else (spec.trip if spec else None)
    if spec is not None and (bus not in case.bus_index
                             or any(frozenset(line) not in case.branch_index for line in trip)):
        problems.append(Problem(f"{path}.name", "a library fault whose bus and lines the case has (F1..F5 are "
                                "IEEE 39's); on another case give bus and trip", describe(f["name"])))
        return None
    if bus is None:
        problems.append(Problem(f"{path}.bus", "a bus number (or a library name)", "nothing"))
    if trip is None:
        problems.append(Problem(f"{path}.trip", "the lines tripped at clearing (or a library name)", "nothing"))
    z = default_z if f["impedance"] == "plant" else f["impedance"]
    if f["t_clear"] <= f["t_fault"]:
        problems.append(Problem(f"{path}.t_clear", f"a time after t_fault ({f['t_fault']:g} s)", describe(f["t_clear"])))
        return None
    if bus is None or trip is None:
        return None
    return FaultRef(f["name"], bus, tuple(trip), f["t_fault"], f["t_clear"], z)


def _build_plant(values: dict | None, problems: list) -> PlantSettings | None:
    if values is None or INVALID in values.values():
        return None
    plant = PlantSettings(**values)
    steps = plant.horizon / plant.dt
    if abs(steps - round(steps)) > 1e-6:
        problems.append(Problem("plant.horizon", f"a whole number of steps of dt = {plant.dt:g} s", describe(plant.horizon)))
        return None
    if plant.activation != "clearing" and plant.activation >= plant.horizon:
        problems.append(Problem("plant.activation", f"a time before the horizon ({plant.horizon:g} s)", describe(plant.activation)))
    return plant


def _parse_grid(raw: Any, case: Case, plant: PlantSettings | None, problems: list):
    grid = parse_mapping(raw, "grid", {
        "fault": Field(lambda v, p, pr: v, None, "", "the main contingency: a library name or a mapping"),
        "events": Field(lambda v, p, pr: v, [], "", "further grid events"),
        "case": Field(lambda v, p, pr: v, DEFAULT_CASE, "", "the network case (checked first, see _parse_case)"),
        "reference": Field(lambda v, p, pr: v, DEFAULT_REFERENCE, "", "the machine without an agent (checked first)"),
    }, problems)
    if grid is None:
        return None, None
    default_z = plant.fault_impedance if plant is not None else None
    fault = None
    events: list[tuple[GridEvent, str]] = []  # with the field path it came from
    if grid["fault"] is not None:
        fault = _parse_fault(grid["fault"], "grid.fault", case, default_z, problems)
        if fault is not None:
            events += [(ev, "grid.fault") for ev in contingency_events(FaultSpec(fault.bus, fault.trip), fault.t_fault,
                                                                        fault.t_clear, fault.impedance)]
    ev_raw = grid["events"]
    if not isinstance(ev_raw, list):
        problems.append(Problem("grid.events", "a list of events", describe(ev_raw)))
        return fault, None
    for i, item in enumerate(ev_raw):
        path = f"grid.events[{i}]"
        kind = item.get("kind") if isinstance(item, dict) else None
        e = parse_mapping(item, path, event_fields(case, kind if kind in EVENT_KINDS else "none"), problems)
        if e is None or INVALID in e.values():
            continue
        if e["kind"] == "fault":
            z = default_z if e["impedance"] == "plant" else e["impedance"]
            ev = GridEvent(e["t"], "fault", bus=e["bus"], impedance=z)
        elif e["kind"] == "clear":
            ev = GridEvent(e["t"], "clear", bus=e["bus"])
        else:
            ev = GridEvent(e["t"], "trip", lines=e["lines"])
        events.append((ev, path))
    return fault, sorted(events, key=lambda item: item[0].t)


def _parse_deployment(raw: Any, gens: tuple[str, ...], reference: str, problems: list) -> dict[str, str]:
    d = parse_mapping(raw, "deployment", deployment_fields(gens, reference), problems)
    if d is None or INVALID in d.values():
        return {}
    return {g: d[g] if g == reference else (d[g] or d["default"]) for g in gens}


def _check_timeline(plant: PlantSettings, events: list[tuple[GridEvent, str]], case: Case, problems: list) -> None:
    """Event times on step boundaries and inside the horizon; clears after faults; trips of
    closed lines; the network stays connected."""

    graph = nx.Graph()
    graph.add_nodes_from(int(b) for b in case.bus_ids)
    graph.add_edges_from((int(case.bus_ids[f]), int(case.bus_ids[t])) for f, t in zip(case.f_bus, case.t_bus))
    faulted: set[int] = set()
    for ev, path in events:
        steps = ev.t / plant.dt
        if abs(steps - round(steps)) > 1e-6:
            problems.append(Problem(path + ".t", f"a time on a step boundary (multiple of dt = {plant.dt:g} s)", describe(ev.t)))
        if ev.t >= plant.horizon:
            problems.append(Problem(path + ".t", f"a time before the horizon ({plant.horizon:g} s)", describe(ev.t)))
        if ev.kind == "fault":
            faulted.add(ev.bus)
        elif ev.kind == "clear":
            if (ev.bus is None and not faulted) or (ev.bus is not None and ev.bus not in faulted):
                problems.append(Problem(path, "a clear after a fault at that bus", f"a clear at {ev.t:g} s with no fault before it"))
            faulted = set() if ev.bus is None else faulted - {ev.bus}
        else:
            for a, b in ev.lines:
                if not graph.has_edge(a, b):
                    problems.append(Problem(path + ".lines", "lines that are still closed", f"[{a}, {b}] tripped twice"))
                else:
                    graph.remove_edge(a, b)
            if not nx.is_connected(graph):
                islands = sorted(min(c) for c in nx.connected_components(graph))
                problems.append(Problem(path + ".lines", "a network that stays connected (islanding is not modelled)",
                                        f"{len(islands)} islands after the trip"))
