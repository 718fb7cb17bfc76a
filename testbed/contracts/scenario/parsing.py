"""Scenario data to a ``Scenario``: ``load_scenario`` (a file) and ``parse_scenario``
(loaded data), section by section against the schema, with every problem as one line
(``source: path: expected ..., found ...``) in one ``ScenarioError``.
"""

from __future__ import annotations

import fnmatch
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from fedgrid.agents import attacks
from fedgrid.agents.balance import Balance
from fedgrid.plant import laws
from fedgrid.plant.faults import FaultSpec, GridEvent, contingency_events
from fedgrid.plant.modes import Mode
from fedgrid.plant.network import Case
from fedgrid.server.strategies import Context, make_strategy
from fedgrid.server.strategies import resolve as resolve_strategy
from fedgrid.testbed.contracts.adversaries import MEASUREMENT, TRAINING, Adversary
from fedgrid.testbed.contracts.names import AGGREGATOR, CENTER, PLANT
from fedgrid.testbed.contracts.netem import FIELD_KINDS, LinkFault, parse_link
from fedgrid.testbed.contracts.outages import Outage, outage_processes
from fedgrid.testbed.contracts.scenario.case_checks import check_timeline, parse_case
from fedgrid.testbed.contracts.scenario.fields import (
    INVALID,
    Problem,
    ScenarioError,
    describe,
    list_entries,
    parse_mapping,
)
from fedgrid.testbed.contracts.scenario.schema import (
    ADVERSARY_FIELDS,
    ADVERSARY_PARAMS,
    BALANCE_FIELDS,
    ESS_RATING_FIELDS,
    EVENT_KINDS,
    FALLBACK_MODES,
    FEDERATION_FIELDS,
    GRID_FIELDS,
    MODEL_FREE_MODES,
    NEEDS_P,
    NEEDS_STEPS,
    NETWORK_FIELDS,
    OUTAGE_FIELDS,
    PLANT_FIELDS,
    RUNTIME_FIELDS,
    SCENARIO_FIELDS,
    TRAINING_FIELDS,
    deployment_fields,
    ess_fields,
    event_fields,
    fault_fields,
    span,
    strategy_params,
)
from fedgrid.testbed.contracts.scenario.settings import (
    EssSettings,
    FaultRef,
    FederationSettings,
    PlantSettings,
    RuntimeSettings,
    Scenario,
    TrainingSettings,
)
from fedgrid.testbed.contracts.scenario.yaml_file import read_yaml


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises ScenarioError listing every problem. A
    relative ``grid.case`` is a folder relative to the file's own folder."""
    path = Path(path)
    problems: list[Problem] = []
    raw = read_yaml(path, "(file)", "a readable scenario file", problems)
    if raw is INVALID:
        raise ScenarioError(problems, str(path))
    return parse_scenario(raw, source=str(path), base=path.parent)


def parse_scenario(raw: Any, source: str = "scenario", base: Path | None = None) -> Scenario:
    """Validate already-loaded scenario data; raises ScenarioError listing every problem. A
    relative ``grid.case`` is a folder relative to ``base`` (default: the working directory).
    ``grid.case`` and ``grid.reference`` are checked first (the case names the buses, lines and
    generators everything else refers to); a problem with either is reported alone."""
    problems: list[Problem] = []
    top = parse_mapping(raw, "", SCENARIO_FIELDS, problems)
    if top is None:
        raise ScenarioError(problems, source)
    case_name, case, reference = parse_case(top["grid"], base, problems)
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
        check_timeline(plant, events, case, problems)
    if training is None and top["training"] is None and top["federation"] is None:  # not a broken one: its problems are said
        for key, mode in (top["deployment"] if isinstance(top["deployment"], dict) else {}).items():
            if _needs_model(mode):
                problems.append(Problem(f"deployment.{key}", " | ".join(MODEL_FREE_MODES) + f" ('{mode}' deploys the learned model: add a training section)", describe(mode)))
        fallback = runtime["fallback"] if runtime is not None else None
        if _needs_model(fallback):
            problems.append(Problem("runtime.fallback", " | ".join(m for m in FALLBACK_MODES if m in MODEL_FREE_MODES) + f" ('{fallback}' needs a training section)", describe(fallback)))
    network = _parse_network(top["network"], plant, runtime, federation, gens, agents, problems)
    outages = _parse_outages(top["outages"], plant, federation, agents, problems)
    adversaries = _parse_adversaries(top["adversaries"], plant, federation, gens, agents, problems)
    ess = _parse_ess(top["ess"], gens, problems)
    if problems:
        raise ScenarioError(problems, source)
    if runtime["fallback"] is None:
        runtime["fallback"] = (Mode.NN if training is not None else Mode.DPFL).value  # plain: written as YAML
    return Scenario(top["name"], top["description"], top["seed"], plant, fault, tuple(ev for ev, _ in events),
                    deployment, RuntimeSettings(**runtime), training, federation, network, outages, case_name, gens,
                    reference, ess, adversaries)


def _needs_model(mode: Any) -> bool:
    """Whether ``mode`` names a law that deploys the learned model (False if it names none)."""
    try:
        return isinstance(mode, str) and laws.resolve(mode).needs_model
    except laws.LawError:
        return False


def _parse_ess(raw: Any, gens: tuple[str, ...], problems: list) -> EssSettings | None:
    """The ``ess`` section (absent or null: None, no ratings): the rating of every generator
    and ``ess.<Gi>`` mappings overriding the keys they give."""
    if raw is None:
        return None
    section = parse_mapping(raw, "ess", ess_fields(gens), problems)
    if section is None:
        return None
    per_gen = {}
    for g in gens:
        over = section[g]
        if over is None:
            continue
        values = parse_mapping(over, f"ess.{g}", ESS_RATING_FIELDS, problems)
        if values is not None:
            per_gen[g] = {k: values[k] for k in ESS_RATING_FIELDS if k in over}
    rating = {k: section[k] for k in ESS_RATING_FIELDS}
    if INVALID in rating.values() or any(INVALID in v.values() for v in per_gen.values()):
        return None
    return EssSettings(**rating, per_gen=per_gen)


def _endpoint_problem(side: str, endpoints: tuple[str, ...]) -> bool:
    return side == PLANT or not any(fnmatch.fnmatchcase(e, side) for e in endpoints)


def latency_steps(ms: float, dt: float, speed: float) -> int:
    """A wall-time delay (ms) under the realtime clock as whole steps: each step lasts
    ``dt / speed`` wall seconds, and a message that misses a step's slot waits for the next."""
    return max(1, math.ceil(ms * 1e-3 * speed / dt - 1e-9))


def _parse_network(raw: Any, plant: PlantSettings | None, runtime: dict | None, fed: FederationSettings | None,
                   gens: tuple[str, ...], agents: tuple[str, ...], problems: list) -> tuple:
    endpoints = tuple(gens) + (CENTER, AGGREGATOR)
    out = []
    for path, f in list_entries(raw, "network", NETWORK_FIELDS, problems):
        kind = f["kind"]
        n = len(problems)
        field_kind = kind in FIELD_KINDS
        if field_kind:
            if f["link"] is not None:
                problems.append(Problem(f"{path}.link", f"nothing ({kind} acts on a generator's field wiring: name it with gen)", describe(f["link"])))
            if f["gen"] is None or _endpoint_problem(f["gen"], endpoints) or f["gen"] in (CENTER, AGGREGATOR):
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
            fl = AGGREGATOR in parsed[:2]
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
    for path, o in list_entries(raw, "outages", OUTAGE_FIELDS, problems):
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
            if o["process"] == CENTER:
                problems.append(Problem(f"{path}.process", "aggregator or an agent (the center takes no part in training)", CENTER))
            if o["back_at"] is not None:
                problems.append(Problem(f"{path}.back_at", "back_after_s (training has no simulated time)", describe(o["back_at"])))
            if o["process"] == AGGREGATOR and o["action"] == "kill" and o["back_after_s"] is None:
                problems.append(Problem(f"{path}.back_after_s", "a delay (training cannot finish without its aggregator)", "nothing"))
        if o["at"] is not None and plant is not None and o["at"] >= plant.horizon:
            problems.append(Problem(f"{path}.at", f"a time before the horizon ({plant.horizon:g} s)", describe(o["at"])))
        if o["back_at"] is not None and o["at"] is not None and o["back_at"] <= o["at"]:
            problems.append(Problem(f"{path}.back_at", f"a time after at ({o['at']:g} s)", describe(o["back_at"])))
        if len(problems) == n:
            out.append(Outage(**o))
    return tuple(out)


def _parse_adversaries(raw: Any, plant: PlantSettings | None, fed: FederationSettings | None, gens: tuple[str, ...],
                       agents: tuple[str, ...], problems: list) -> tuple[Adversary, ...]:
    out: list[Adversary] = []
    for path, a in list_entries(raw, "adversaries", ADVERSARY_FIELDS, problems):
        n = len(problems)
        cls = attacks.resolve(a["attack"])
        stage, defaults, builtin = cls.stage, dict(cls.params), a["attack"] in attacks.BUILT_IN
        hosts = fed.clients if stage == TRAINING and fed is not None else agents
        for g in a["gen"]:
            if g not in hosts:
                problems.append(Problem(f"{path}.gen", f"{'a client of the federation' if stage == TRAINING else 'a generator with an agent'} "
                                        f"({span(hosts)})", describe(g)))
        if stage == TRAINING:
            if fed is None:
                problems.append(Problem(f"{path}.attack", "a measurement or set-point attack (a training attack needs a training section)", describe(a["attack"])))
            elif a["rounds"] is not None and a["rounds"][0] > fed.rounds:
                problems.append(Problem(f"{path}.rounds", f"rounds within federation.rounds ({fed.rounds})", describe(list(a["rounds"]))))
            if a["window"] is not None:
                problems.append(Problem(f"{path}.window", "rounds (a training attack acts in rounds)", describe(list(a["window"]))))
        else:
            if a["rounds"] is not None:
                problems.append(Problem(f"{path}.rounds", "a window (an execution attack acts in simulated seconds)", describe(list(a["rounds"]))))
            if a["window"] is not None and plant is not None and a["window"][0] >= plant.horizon:
                problems.append(Problem(f"{path}.window", f"a window that starts before the horizon ({plant.horizon:g} s)", describe(list(a["window"]))))
        if stage != MEASUREMENT:
            for key in ("target", "signal"):
                if a[key] != ADVERSARY_FIELDS[key].default:
                    problems.append(Problem(f"{path}.{key}", f"nothing ({a['attack']} is not a measurement attack)", describe(a[key])))
        if cls.needs_record:  # replay: the frames it plays back
            if a["record"] is None:
                problems.append(Problem(f"{path}.record", "the window of frames to play back ([r0, r1] s)", "nothing"))
            elif a["window"] is None or a["record"][1] > a["window"][0] + 1e-9:
                problems.append(Problem(f"{path}.record", "a window that ends before the attack's window starts (the frames must be recorded first)",
                                        describe(list(a["record"]))))
        elif a["record"] is not None:
            problems.append(Problem(f"{path}.record", "nothing (record is replay's)", describe(list(a["record"]))))
        given = {k: a[k] for k in ADVERSARY_PARAMS if a[k] is not None}
        if not builtin:  # a user's attack: its parameters under params (the top-level keys are the built-ins')
            for key in given:
                problems.append(Problem(f"{path}.{key}", f"nothing ({a['attack']}'s parameters go under params)", describe(a[key])))
            given = dict(a["params"] or {})
        elif a["params"] is not None:
            problems.append(Problem(f"{path}.params", f"nothing ({a['attack']}'s parameters are keys of their own)",
                                    describe(a["params"])))
        for key in given:
            if key not in defaults:
                allowed = ", ".join(defaults) or "none"
                where = f"{path}.{key}" if builtin else f"{path}.params.{key}"
                problems.append(Problem(where, f"nothing ({a['attack']} takes {allowed})", describe(given[key])))
        if len(problems) == n:
            params = tuple((k, float(given[k] if k in given else d)) for k, d in defaults.items()
                           if k in given or d is not None)
            adv = Adversary(tuple(a["gen"]), a["attack"], a["rounds"], a["window"], a["target"], a["signal"], a["record"],
                            params)
            clash = next((o for o in out if o.stage == adv.stage and o.target == adv.target and set(o.gens) & set(adv.gens)
                          and _overlap(o, adv)), None)
            if clash is not None:
                problems.append(Problem(f"{path}", f"one {adv.stage} attack per host (and target) at a time",
                                        f"it overlaps {clash.describe()}"))
                continue
            out.append(adv)
    return tuple(out)


def _overlap(a: Adversary, b: Adversary) -> bool:
    """Whether two attacks of one stage are active at once (in rounds, or simulated time)."""
    if a.stage == TRAINING:
        ra, rb = a.rounds or (1, 10**9), b.rounds or (1, 10**9)
        return ra[0] <= rb[1] and rb[0] <= ra[1]
    wa, wb = a.window or (0.0, math.inf), b.window or (0.0, math.inf)
    return wa[0] < wb[1] and wb[0] < wa[1]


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
    faults = _parse_training_faults(tr_raw, tr, case, default_z, problems)
    fault = faults[0][1] if faults and all(f is not None for _, f in faults) else None
    if plant is not None:
        steps = tr["horizon"] / plant.dt
        if abs(steps - round(steps)) > 1e-6:
            problems.append(Problem("training.horizon", f"a whole number of steps of dt = {plant.dt:g} s", describe(tr["horizon"])))
        elif fault is not None:
            for path, f in faults:
                n = len(problems)
                for name, t in (("t_fault", f.t_fault), ("t_clear", f.t_clear)):
                    if abs(t / plant.dt - round(t / plant.dt)) > 1e-6 or t >= tr["horizon"]:
                        problems.append(Problem(f"{path}.{name}", f"a time on a step boundary before training.horizon ({tr['horizon']:g} s)", describe(t)))
                if len(problems) == n:  # its trips must leave the network connected
                    events = contingency_events(FaultSpec(f.bus, f.trip), f.t_fault, f.t_clear, f.impedance)
                    check_timeline(replace(plant, horizon=tr["horizon"]), [(ev, path) for ev in events], case, problems)
    balance = _parse_balance(tr["balance"], problems)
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
    _check_strategy_builds(fed, case, problems)
    if problems:
        return None, None
    several = tuple(f for _, f in faults) if len(faults) > 1 else None
    return (TrainingSettings(**{**tr, "fault": fault, "faults": several, "balance": balance}),
            FederationSettings(**fed))


def _parse_training_faults(tr_raw: dict, tr: dict, case: Case, default_z: complex | None,
                           problems: list) -> list[tuple[str, FaultRef | None]]:
    """``training.fault`` or ``training.faults`` (not both): (path, fault) of each training
    run, a fault None after a problem. A list of one is the same run as ``training.fault``."""
    if tr["faults"] is None:
        return [("training.fault", _parse_fault(tr["fault"], "training.fault", case, default_z, problems))]
    if "fault" in tr_raw:
        problems.append(Problem("training.faults", "either training.fault or training.faults, not both",
                                "both"))
        return []
    if not isinstance(tr["faults"], list) or not tr["faults"]:
        problems.append(Problem("training.faults", "a non-empty list of faults (library names or mappings as "
                                "training.fault)", describe(tr["faults"])))
        return []
    out = [(f"training.faults[{i}]", _parse_fault(raw, f"training.faults[{i}]", case, default_z, problems))
           for i, raw in enumerate(tr["faults"])]
    return out


def _parse_balance(raw: Any, problems: list) -> Balance | None:
    """``training.balance``: null (every sample) or a mapping of BALANCE_FIELDS."""
    if raw is None:
        return None
    b = parse_mapping(raw, "training.balance", BALANCE_FIELDS, problems)
    if b is None or INVALID in b.values():
        return None
    return Balance(**b)


def _check_strategy_builds(fed: dict, case: Case, problems: list) -> None:
    """The strategy builds for this case and these clients (``from_context``: e.g. no more
    slow-coherency areas than machines), so that the aggregator cannot fail to start."""
    context = Context(fed["clients"], {g: float(h) for g, h in zip(case.gen_names, case.inertia_s)}, case)
    try:
        make_strategy(fed["strategy"], context, fed["strategy_params"])
    except (ValueError, KeyError, TypeError, ArithmeticError) as exc:
        problems.append(Problem("federation.strategy_params", "parameters the strategy accepts for this case and "
                                "these clients", f"{fed['strategy']}: " + " ".join(str(exc).split())[:200]))


def _parse_fault(raw: Any, path: str, case: Case, default_z: complex | None, problems: list) -> FaultRef | None:
    """A contingency: a library name, or a mapping of FAULT_FIELDS."""
    f_raw = {"name": raw} if isinstance(raw, str) else raw
    f = parse_mapping(f_raw, path, fault_fields(case), problems)
    if f is None or INVALID in f.values():
        return None
    spec = case.faults.get(f["name"])
    bus = f["bus"] if f["bus"] is not None else (spec.bus if spec else None)
    trip = f["trip"] if f["trip"] is not None else (spec.trip if spec else None)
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
    grid = parse_mapping(raw, "grid", GRID_FIELDS, problems)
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
        e = parse_mapping(item, path, event_fields(case, kind if kind in EVENT_KINDS else None), problems)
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
    return {g: (d[g] or d["reference"]) if g == reference else (d[g] or d["default"]) for g in gens}
