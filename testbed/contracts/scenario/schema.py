"""The scenario schema: a table of ``Field``s per section (key, parser, default, unit, doc;
the README's scenario reference is these tables) and the value parsers only scenarios use.

Units: pu on 100 MVA, rad, rad/s, simulated seconds (``s``), wall seconds (``wall s``).
"""

from __future__ import annotations

import math

from fedgrid.agents import attacks
from fedgrid.agents.targets import TARGETS
from fedgrid.plant import laws
from fedgrid.plant.faults import T_CLEAR_S, T_FAULT_S
from fedgrid.plant.modes import Mode
from fedgrid.plant.network import DEFAULT_CASE, Case
from fedgrid.server.strategies import REGISTRY as STRATEGIES
from fedgrid.server.strategies import StrategyError
from fedgrid.server.strategies import resolve as resolve_strategy
from fedgrid.testbed.contracts.adversaries import ATTACKS, FDI_TARGETS, SIGNALS
from fedgrid.testbed.contracts.netem import FAULT_KINDS, FIELD_KINDS
from fedgrid.testbed.contracts.outages import ACTIONS
from fedgrid.testbed.contracts.scenario.fields import (
    INVALID,
    REQUIRED,
    Field,
    Parser,
    Problem,
    any_text,
    as_is,
    boolean,
    choice,
    describe,
    integer,
    interval,
    join_path,
    number,
    text,
)

MODES = tuple(laws.BUILT_IN)  # the built-in laws, in the registry's order
REFERENCE_MODES = tuple(n for n in MODES if laws.LAWS[n].on_reference)
FALLBACK_MODES = tuple(n for n in MODES if laws.LAWS[n].fallback)
MODEL_FREE_MODES = tuple(n for n in MODES if not laws.LAWS[n].needs_model)


def resolved(v, path, problems, resolve, error: type[Exception], expected: str):
    """The class a registry's ``resolve`` gives for ``v`` (a name or ``module:Class``), or
    INVALID with the problem: ``expected`` for a name it does not know, the importer's
    reason for a ``module:Class`` it cannot take."""
    if not isinstance(v, str):
        problems.append(Problem(path, expected, describe(v)))
        return INVALID
    try:
        return resolve(v)
    except error as exc:
        problems.append(Problem(path, expected if ":" not in v else str(exc), describe(v)))
        return INVALID


def law_spec(where: str = "deployment") -> Parser:
    """A control law (``plant.laws``): a registered name or ``module:Class`` (registered on
    the way); ``where`` ``reference``: one the reference machine can run; ``fallback``: one an
    agent may fall back to."""
    shown = {"deployment": MODES, "reference": REFERENCE_MODES, "fallback": FALLBACK_MODES}[where]

    def parse(v, path, problems):
        expected = "one of " + " | ".join(shown) + ", or module:Class"
        cls = resolved(v, path, problems, laws.resolve, laws.LawError, expected)
        if cls is INVALID:
            return INVALID
        if where == "reference" and not cls.on_reference:
            problems.append(Problem(path, f"one of {' | '.join(shown)}, or a law the plant can compute (no agent there)",
                                    describe(v)))
            return INVALID
        if where == "fallback" and not cls.fallback:
            problems.append(Problem(path, expected + " an agent may fall back to", describe(v)))
            return INVALID
        return v
    return parse


DEFAULT_REFERENCE = "G1"  # grid.reference: the machine without an agent (IEEE 39's G1, the external system)


# ---------------------------------------------------------------------------------------------
# Value parsers of scenario values.

def widths(v, path, problems):
    if not (isinstance(v, list) and v and all(isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= 1024 for w in v)):
        problems.append(Problem(path, "a non-empty list of layer widths (integers 1..1024)", describe(v)))
        return INVALID
    return tuple(v)


def generators(v, path, problems):
    """A non-empty list of distinct generator names (that each has an agent is checked
    against the case, see ``parsing._parse_learning``)."""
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
            problems.append(Problem(join_path(path, key), f"a parameter of {cls.__name__} (known: "
                                    + (", ".join(cls.parameters) or "none") + ")", "an unknown key"))
            continue
        lo = cls.parameters[key].lo
        out[key] = number(lo, what=f"a number >= {lo:g}" if lo is not None else "a number")(value, join_path(path, key), problems)
    return None if INVALID in out.values() else out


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


def library_fault(case: Case) -> Parser:
    """A name of the case's fault library (``faults.csv``), or None (a fault given by bus and trip)."""
    def parse(v, path, problems):
        if v is None:
            return None
        if not case.faults:
            problems.append(Problem(path, "bus and trip (this case has no fault library: no faults.csv)", describe(v)))
            return INVALID
        return choice(*case.faults)(v, path, problems)
    return parse


def line_list(case: Case) -> Parser:
    def parse(v, path, problems):
        if not isinstance(v, list) or not v:
            problems.append(Problem(path, "a non-empty list of lines [from_bus, to_bus]", describe(v)))
            return INVALID
        out = [line_pair(case)(item, f"{path}[{i}]", problems) for i, item in enumerate(v)]
        return INVALID if INVALID in out else tuple(out)
    return parse


# ---------------------------------------------------------------------------------------------
# The sections. The top level and ``grid`` hold sections checked by their own parsers (in
# ``parsing``): their values pass through here as they are.

SCENARIO_FIELDS = {
    "name": Field(text, REQUIRED, "", "scenario name, used in the run directory name"),
    "description": Field(any_text, "", "", "free text"),
    "seed": Field(integer(), 0, "", "seed of every random choice"),
    "plant": Field(as_is, {}, "", "plant settings"),
    "grid": Field(as_is, {}, "", "grid events"),
    "deployment": Field(as_is, {}, "", "control mode per generator"),
    "runtime": Field(as_is, {}, "", "how the processes run"),
    "training": Field(as_is, None, "", "make a learned model first (see TRAINING_FIELDS)"),
    "federation": Field(as_is, None, "", "federated rounds (see FEDERATION_FIELDS)"),
    "network": Field(as_is, [], "", "emulated link faults (see NETWORK_FIELDS)"),
    "outages": Field(as_is, [], "", "scripted process outages under testbed up (see OUTAGE_FIELDS)"),
    "adversaries": Field(as_is, [], "", "compromised hosts and what they send (see ADVERSARY_FIELDS)"),
    "ess": Field(as_is, None, "", "ESS ratings applied by the plant (see ess_fields); absent: unlimited"),
}

GRID_FIELDS = {
    "fault": Field(as_is, None, "", "the main contingency: a library name or a mapping"),
    "events": Field(as_is, [], "", "further grid events"),
    "case": Field(as_is, DEFAULT_CASE, "", "the network case (checked first, see case_checks.parse_case)"),
    "reference": Field(as_is, DEFAULT_REFERENCE, "", "the machine without an agent (checked first)"),
}

PLANT_FIELDS = {
    "dt": Field(number(0.0, lo_open=True, hi=1.0, what="a step in seconds, 0 < dt <= 1"), 0.01, "s", "integration step and PMU sampling interval"),
    "horizon": Field(number(0.0, lo_open=True, what="a positive duration in seconds"), 300.0, "s", "simulated duration"),
    "damping": Field(number(0.0, what="a damping D >= 0"), 0.1, "pu power per rad/s", "D_i of every machine"),
    "alpha": Field(number(0.0, what="a gain >= 0"), 0.5, "pu power per rad/s", "frequency gain of P_d"),
    "beta": Field(number(0.0, what="a gain >= 0"), 0.005, "pu power per rad", "phase gain of P_d"),
    "activation": Field(activation, "clearing", "s", "when control starts: 'clearing' (first fault clearing) or a time"),
    "setpoint": Field(choice("activation", "pre_fault"), "activation", "", "delta*: the rotor angle at activation, or the pre-fault angle"),
    "washout_s": Field(number(0.0, what="a time constant >= 0 in seconds"), 0.0, "s", "T_w of the angle washout: delta_ref follows delta after activation (0: delta* held, the paper)"),
    "washout_omega_s": Field(number(0.0, what="a time constant >= 0 in seconds"), 0.0, "s", "the same lag on omega (0: omega_ref = 0, the paper)"),
    "energy_filter": Field(boolean, False, "", "where omega_i P_i > 0 (the ESS would pump energy into the swing) P_i = -alpha omega_i instead, at every law (plant.energy_filter)"),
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
    "fallback": Field(law_spec("fallback"), None, "", "what an agent does without the center's command: " + " | ".join(FALLBACK_MODES) + " (nn: the learned model); default nn when the scenario trains a model, else dpfl"),
}


def fault_fields(case: Case) -> dict[str, Field]:
    return {
        # null: no library fault (as a resolved scenario writes a fault given by bus and trip)
        "name": Field(library_fault(case), None, "",
                      "a fault of the case's library (its faults.csv; IEEE 39: the paper's F1..F5 and the training "
                      "contingencies T1..T4): gives bus and trip"),
        "bus": Field(bus_number(case), None, "", "faulted bus (required without name)"),
        "trip": Field(line_list(case), None, "", "lines tripped at clearing (required without name)"),
        "t_fault": Field(number(0.0, what="a time >= 0 in seconds"), T_FAULT_S, "s", "fault inception"),
        "t_clear": Field(number(0.0, what="a time >= 0 in seconds"), T_CLEAR_S, "s", "clearing by the trip"),
        "impedance": Field(impedance, "plant", "pu", "[r, x]; default plant.fault_impedance"),
    }


EVENT_KINDS = ("fault", "clear", "trip")


def event_fields(case: Case, kind: str | None) -> dict[str, Field]:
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
    "fault": Field(as_is, "F1", "", "the training contingency, as grid.fault (a library name or a mapping)"),
    "faults": Field(as_is, None, "", "several training contingencies instead of training.fault: a list of faults as "
                    "training.fault, one training run each from the same pre-fault equilibrium; every agent's data set "
                    "is its samples of all the runs, in list order"),
    "horizon": Field(number(0.0, lo_open=True, what="a positive duration in seconds"), 1000.0, "s", "simulated duration of the training run (CPFL at every generator)"),
    "collection": Field(choice("block", "lockstep"), "block", "", "block: the plant simulates the training run offline and streams it in blocks (fast); lockstep: the center's commands drive it step by step through the agents"),
    "rocof": Field(boolean, True, "", "RoCoF in the features (input width 4) or not (3)"),
    "hidden": Field(widths, (32, 16), "", "hidden layer widths of the ChebyKAN"),
    "degree": Field(integer(1, "an integer >= 1"), 4, "", "Chebyshev degree of every layer"),
    "epochs": Field(integer(1, "an integer >= 1"), 1, "", "local epochs per round"),
    "batch_size": Field(integer(1, "an integer >= 1"), 256, "samples", "local mini-batch size"),
    "learning_rate": Field(number(0.0, lo_open=True, what="a positive step size"), 1e-3, "", "Adam step size"),
    "fedprox_mu": Field(number(0.0, what="a weight >= 0"), 0.0, "", "FedProx proximal term (mu/2)||theta - theta_G||^2; 0 = off"),
    "balance": Field(as_is, None, "", "transient against settled tail in local training (see BALANCE_FIELDS); null = every recorded sample"),
    "target": Field(choice(*TARGETS), "p_a", "", "what local training fits: p_a (the recorded label) or p_a_transient (P_a less its value at the end of its training run: 0 at rest)"),
}

BALANCE_FIELDS = {  # training.balance: which recorded samples local training uses (agents/balance.py)
    "transient_s": Field(number(0.0, what="a duration >= 0 in seconds"), 20.0, "s",
                         "every sample within this time of its training run's activation is kept"),
    "tail_stride": Field(integer(1, "an integer >= 1"), 10, "samples",
                         "after it, every tail_stride-th sample is kept (1 = all)"),
}

FEDERATION_FIELDS = {
    "strategy": Field(strategy_name, "iiwfedavg", "", "aggregation: " + "; ".join(f"{n}: {c.summary}" for n, c in STRATEGIES.items())
                      + "; or a user's class as module:Class"),
    "strategy_params": Field(as_is, None, "", "the strategy's declared parameters (name: number), defaults for those not given"),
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


def gen_or_gens(v, path, problems):
    """One generator name or a non-empty list of distinct ones (checked against the case by
    ``parsing._parse_adversaries``)."""
    if isinstance(v, str) and v:
        return (v,)
    return generators(v, path, problems)


def _by_stage(stage: str) -> str:
    return " | ".join(a for a, (s, _) in ATTACKS.items() if s == stage)


def attack_spec(v, path, problems):
    """An attack of the registry (``agents.attacks``) by name, or a user's ``module:Class``."""
    expected = "one of " + " | ".join(ATTACKS) + ", or module:Class"
    return INVALID if resolved(v, path, problems, attacks.resolve, attacks.AttackError, expected) is INVALID else v


def finite_numbers(v, path, problems):
    """A mapping of names to finite numbers (a user's attack's parameters)."""
    if not isinstance(v, dict) or not all(isinstance(k, str) and isinstance(x, (int, float)) and not isinstance(x, bool)
                                          and math.isfinite(x) for k, x in v.items()):
        problems.append(Problem(path, "a mapping of names to finite numbers", describe(v)))
        return INVALID
    return {k: float(x) for k, x in v.items()}


_FINITE = number(what="a finite number")
ADVERSARY_FIELDS = {
    "gen": Field(gen_or_gens, REQUIRED, "", "the compromised generator's host (an agent, G2..G10 on IEEE 39), or a list of colluders"),
    "attack": Field(attack_spec, REQUIRED, "", f"training: {_by_stage('training')}; measurement: {_by_stage('measurement')}; set-point: {_by_stage('setpoint')}"),
    "rounds": Field(interval(1, "[r0, r1], whole rounds, 1 <= r0 <= r1", integral=True), None, "rounds", "training attacks: active in rounds r0..r1 (absent: every round)"),
    "window": Field(interval(0.0, "[t0, t1] in simulated seconds, 0 <= t0 < t1"), None, "s", "measurement and set-point attacks: active for t0 <= t < t1 of the execution (absent: the whole run)"),
    "target": Field(choice(*FDI_TARGETS), "local_pmu", "", "measurement attacks: the agent's own PMU, or the generator's entry of the center's PDC feed"),
    "signal": Field(choice(*SIGNALS), "omega", "", "measurement attacks: the speed deviation (rad/s) or the rotor angle (rad)"),
    "record": Field(interval(0.0, "[r0, r1] in simulated seconds, 0 <= r0 < r1"), None, "s", "replay: the window whose frames are played back (it must end before the attack's window starts)"),
    "factor": Field(_FINITE, None, "x", "scale: the update's change times this (default 10); step: the signal times this (default 2)"),
    "sigma": Field(number(0.0, lo_open=True, what="a positive number"), None, "", "gaussian: parameter noise (default 1.0); noise: signal noise (default 0.05)"),
    "z": Field(_FINITE, None, "std", "alie: how many standard deviations below the mean (absent: Baruch et al.'s quantile)"),
    "epsilon": Field(_FINITE, None, "x", "ipm: the colluders send -epsilon times their mean change (default 0.5)"),
    "lag": Field(integer(1, "a whole number >= 1"), None, "", "stale: rounds back (default 1); delay: steps back (default 10)"),
    "value": Field(_FINITE, None, "", "bias: added to the signal (default 0.1, rad/s or rad); saturate: the set-point (pu, default 4); random: the amplitude (pu, default 4)"),
    "rate": Field(_FINITE, None, "per s", "ramp: the signal's drift per simulated second (default 0.05)"),
    "copies": Field(integer(1, "a whole number >= 1"), None, "messages", "flood: stale copies sent per step beside the action (default 100)"),
    "params": Field(finite_numbers, None, "", "a user's attack (module:Class): its parameters, {name: value} (defaults: the class's params)"),
}
ADVERSARY_PARAMS = ("factor", "sigma", "z", "epsilon", "lag", "value", "rate", "copies")


def optional_number(lo: float, lo_open: bool, what: str) -> Parser:
    """null (unlimited), or a finite number above ``lo`` (at least ``lo`` unless ``lo_open``)."""
    parse_number = number(lo, lo_open=lo_open, what=what)

    def parse(v, path, problems):
        return None if v is None else parse_number(v, path, problems)
    return parse


# One generator's ESS rating (plant/ess.py): every generator's unless ess.<Gi> overrides it.
ESS_RATING_FIELDS = {
    "power_limit_pu": Field(optional_number(0.0, False, "null (unlimited) or a power limit >= 0 in pu"), None, "pu",
                            "|P_ESS| <= this; null = unlimited; 0 = no ESS"),
    "energy_pu_s": Field(optional_number(0.0, True, "null (unlimited) or an energy capacity > 0 in pu s"), None,
                         "pu s", "energy capacity (1 pu s = base MVA x 1 s); null = unlimited (no state of charge)"),
    "soc0": Field(number(0.0, hi=1.0, what="a state of charge 0 <= soc0 <= 1"), 0.5, "",
                  "state of charge at t = 0, a fraction of energy_pu_s"),
}


def ess_fields(generators: tuple[str, ...]) -> dict[str, Field]:
    """The ``ess`` section: the rating of every generator (``ESS_RATING_FIELDS``) and, per
    generator of the case, a mapping of those keys that overrides it for that one."""
    fields = dict(ESS_RATING_FIELDS)
    for g in generators:
        fields[g] = Field(as_is, None, "", "overrides of this generator's rating (keys as above)")
    return fields


def deployment_fields(generators: tuple[str, ...], reference: str) -> dict[str, Field]:
    """``default`` and one key per generator of the case: the reference machine first
    (``grid.reference``, G1 on IEEE 39), then the others in the case's order."""
    modes = law_spec()  # a mode that needs a model needs a training section: see parse_scenario
    fields = {"default": Field(modes, Mode.CPFL.value, "", "mode of the generators with an agent not listed (G2..G10 on IEEE 39)")}
    fields["reference"] = Field(law_spec("reference"), Mode.CPFL.value, "",
                                "the reference machine's mode, whichever machine it is (experiments over several cases); "
                                "it keeps CPFL ('conventional') unless set; it has no agent, so no 'nn'")
    fields[reference] = Field(law_spec("reference"), None, "", "the reference machine by its name (wins over deployment.reference)")
    for g in (g for g in generators if g != reference):
        fields[g] = Field(modes, None, "", "default: deployment.default")
    return fields
