"""Checks against the network case: ``grid.case`` (a shipped case, or a user's folder whose
power flow and network reduction must work) and ``grid.reference``; the grid events'
timeline on the case's network (step boundaries, horizon, clears after faults, no island);
the one place a scenario's grid model is loaded (``grid_model``) and checked
(``check_model``)."""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from fedgrid.plant.faults import GridEvent
from fedgrid.plant.importers.fault_library import write_fault_library
from fedgrid.plant.importers.folder import convert
from fedgrid.plant.model import GridModel
from fedgrid.plant.network import (
    CASE_FILES,
    DEFAULT_CASE,
    SHIPPED_CASES,
    Case,
    CaseError,
    case_files,
    islands,
    load_case,
)
from fedgrid.plant.powerflow import PowerFlowError
from fedgrid.plant.reduction import Topology
from fedgrid.testbed.contracts.scenario.fields import Problem, describe
from fedgrid.testbed.contracts.scenario.settings import PlantSettings, Scenario

_MODELS: dict[tuple, GridModel] = {}  # one per case and version of its files, in this process


def grid_model(scenario: Scenario) -> GridModel:
    """The grid model of the scenario's case (``grid.case``): the one place where shells,
    runs and tools load the network they simulate. Built once per case in a process (a
    model is never changed after it is built; a case folder's files changed on disk make a
    new one): the fork server builds it before forking the roles, which share it."""
    key = (scenario.case,) if scenario.case in SHIPPED_CASES else (
        scenario.case, *((p.name, p.stat().st_mtime_ns, p.stat().st_size) for p in map(Path, case_files(scenario.case))))
    if key not in _MODELS:
        _MODELS[key] = GridModel.load(scenario.case)
    return _MODELS[key]


def check_model(scenario: Scenario, model: GridModel) -> None:
    """ValueError unless ``model`` is a model of the scenario's case (its generators, in order)."""
    if model.case.gen_names != scenario.generators:
        raise ValueError(f"the grid model's generators {', '.join(model.case.gen_names)} are not those of "
                         f"{scenario.name}'s case {scenario.case} ({', '.join(scenario.generators)})")


CASE_EXPECTED = (" or ".join(f"'{n}'" for n in SHIPPED_CASES) + " or a case folder with " + ", ".join(CASE_FILES)
                 + " (as plant/data/ieee39/), or its source files ([case.raw, case.dyr] or [case.m, case.dyr])")
SOURCE_SUFFIXES = (".raw", ".m", ".dyr")  # files grid.case may name: converted once into a cached folder
IMPORT_FORMAT = 1  # bump when the importers' output changes: the cached folders are made again


def cases_cache() -> Path:
    """Where case folders converted from source files are kept: ``$XDG_CACHE_HOME/fedgrid/cases``
    (``~/.cache/fedgrid/cases``), one folder per set of source files by their contents."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fedgrid" / "cases"


def converted_case(paths: list[Path]) -> Path:
    """The case folder of the source files ``paths`` (``testbed case import``'s conversion,
    fault library included), made once and kept in ``cases_cache()`` under the sha256 of the
    files' names and bytes; CaseError (one line) when they cannot be converted."""
    digest = hashlib.sha256(f"format {IMPORT_FORMAT}".encode())
    for p in sorted(paths, key=lambda p: p.name):
        try:
            digest.update(p.name.encode() + b"\0" + p.read_bytes())
        except OSError as exc:
            raise CaseError(f"{p}: {exc.strerror or exc}") from None
    folder = cases_cache() / f"{paths[0].stem}-{digest.hexdigest()[:16]}"
    if not (folder / "gen_dynamics.csv").exists():
        work = folder.with_name(f"{folder.name}.{os.getpid()}.tmp")
        shutil.rmtree(work, ignore_errors=True)
        convert(paths, work)
        write_fault_library(work)
        try:
            work.rename(folder)  # atomic: a process converting the same files at once keeps its own
        except OSError:
            shutil.rmtree(work, ignore_errors=True)
    return folder


def _case_path(v: str | list, base: Path | None) -> str:
    """A shipped case's name as it is; a folder as an absolute path (relative to ``base``);
    source files (a ``.raw`` or ``.m`` and its ``.dyr``) as the absolute path of their
    converted folder."""
    if isinstance(v, str) and v in SHIPPED_CASES:
        return v
    paths = [Path(x).expanduser() for x in ([v] if isinstance(v, str) else v)]
    paths = [(p if p.is_absolute() else Path(base if base is not None else Path.cwd()) / p).resolve() for p in paths]
    if isinstance(v, list) or paths[0].suffix.lower() in SOURCE_SUFFIXES:
        return str(converted_case(paths))
    return str(paths[0])


@functools.cache
def _shipped_case(name: str) -> Case:
    """A shipped case, read once per process (validation only reads it)."""
    return load_case(name)


def default_reference(case: Case) -> str:
    """The machine without an agent when ``grid.reference`` is not given: the one of largest
    inertia H (the first of equals), IEEE 39's G1 (H = 500 s, the external system)."""
    return case.gen_names[int(np.argmax(case.inertia_s))]


def parse_case(raw: Any, base: Path | None, problems: list) -> tuple[str | None, Case | None, str | None]:
    """``grid.case`` (loaded, and for a user's case its power flow and network reduction
    tried) and ``grid.reference`` (a generator of it): (case name or path, case, reference),
    the case None after a problem."""
    grid = raw if isinstance(raw, dict) else {}
    v = grid.get("case", DEFAULT_CASE)
    files = isinstance(v, list) and v and all(isinstance(x, str) and x.strip() for x in v)
    if not files and (not isinstance(v, str) or not v.strip()):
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
    reference = grid.get("reference", default_reference(case))
    if not isinstance(reference, str) or reference not in case.gen_names:
        problems.append(Problem("grid.reference", f"a generator of the case ({', '.join(case.gen_names)})",
                                describe(reference)))
        return None, None, None
    return name, case, reference


def check_timeline(plant: PlantSettings, events: list[tuple[GridEvent, str]], case: Case, problems: list) -> None:
    """Event times on step boundaries and inside the horizon; clears after faults; trips of
    closed lines; the network stays connected."""

    buses = [int(b) for b in case.bus_ids]
    circuits = Counter(_pair(buses[f], buses[t]) for f, t, on in zip(case.f_bus, case.t_bus, case.branch_on) if on)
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
                if not circuits[_pair(a, b)]:
                    problems.append(Problem(path + ".lines", "lines that are still closed", f"[{a}, {b}] tripped twice"))
                else:
                    circuits[_pair(a, b)] -= 1  # parallel circuits count apart: a trip opens one of them
            parts = len(islands(buses, [p for p, n in circuits.items() if n]))
            if parts > 1:
                problems.append(Problem(path + ".lines", "a network that stays connected (islanding is not modelled)",
                                        f"{parts} islands after the trip"))


def _pair(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a <= b else (b, a)
