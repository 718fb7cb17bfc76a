"""``testbed experiment FILE_OR_DIR [--out DIR] [--jobs N | --ray ADDRESS]``: run a set of scenarios and tabulate them.

The target is an experiment file (a mapping with ``experiment:``, see below), one scenario
file, or a directory of scenario files (``*.yaml``, in name order). Every
file is validated before anything runs. Each scenario runs, one after another (or ``--jobs
N`` at once, each a job process: ``testbed.tools.jobs``; or ``--ray ADDRESS``, each a task on a
Ray cluster: ``testbed.tools.ray_sweep``), into
``DIR/<scenario name>/`` (a complete run directory): with ``testbed up`` when it scripts
process outages (they need real processes), otherwise in one process (``testbed run``; the
two give the same trajectories). Trained models come from and go to the model cache: with
``--out DIR`` its own, ``DIR/cache/``; without, the one ``testbed run`` and ``testbed up``
use (``logs/cache/``), so a model trained once is not trained again.
``DIR/summary.md`` and ``DIR/summary.json`` hold one row per scenario: the average stability
time and synchrony, the worst nadir, the fallback steps and which generators fell back,
the training rounds (with partial participation, and lost: configured but not recorded),
the messages dropped on emulated links, the outages, and the wall time. A scenario that
fails gets its reason in the row and the others still run; Ctrl-C stops the experiment
(the running scenario's processes first) and leaves the summary of what finished.

An experiment file defines a grid of scenario variants and the tables to make of them::

    experiment: table3                 # names the runs: table3_<label>_<label>
    description: ...
    base: {...}                        # a scenario mapping, or the path of a scenario file
    variants:                          # axes; a cell is one label per axis, in order
      fault: {F2: {grid: {fault: F2}}, F3: {grid: {fault: F3}}}
      controller: {CPFL: {deployment: {default: cpfl}, training: null}, ...}
    tables:
      - title: Average stability time (s)
        rows: fault                    # an axis, or a list of labels for the value
        columns: controller
        value: average_stability_time_s   # a path into metrics.json, {row} and {col} filled in;
                                          # top.<field>.<n>: the n-th generator by that field
        paper: {F2: [11.5, 87.9, ...]}    # optional: the paper's numbers, per row in column order

Each variant is the base deep-merged with its labels' overrides (``null`` removes a key); an
override may be the path of a scenario file (relative to the experiment file), whose mapping
is the override, so that ``variants: {scenario: {a: ../resilience/a.yaml, ...}}`` without a
base runs a set of whole scenarios. A table's value may also name a summary figure that is
not a path of ``metrics.json``: ``worst_nadir``, ``fallback_steps``, ``partial_rounds``,
``messages_dropped`` (``DERIVED``).
Each table is printed with every cell as ``here / paper`` where the paper has a number.

Seeds: ``seeds: 5`` (seeds 0..4) or ``seeds: [3, 7, 11]`` runs every cell once per seed (the
scenario's top-level ``seed``, from which the training and the link-fault draws derive),
named ``<cell>_s<seed>``. A table cell is then the mean with its Student t 95 % interval over
the seeds with a finite value, and how many seeds gave one (settled, for a stability time)
and how many stayed synchronous (``testbed.tools.seed_stats``); the per-seed values are in
``summary.json``. Paired comparisons need seeds::

    comparisons:
      - title: RoCoF (with - without), average stability time (s)
        axis: controller              # the axis whose two labels are compared, seed by seed
        a: IIW_RoCoF
        b: IIW_noRoCoF
        value: average_stability_time_s
        digits: 1

give, for every combination of the other axes' labels, the mean difference a - b over the
seeds where both are finite, its 95 % interval, and ``finding: yes`` only when the interval
excludes zero.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fedgrid.testbed.contracts.rundir import _json_safe, default_run_dir, write_scenario
from fedgrid.testbed.contracts.scenario import Scenario, ScenarioError, grid_model, load_scenario, parse_scenario
from fedgrid.testbed.runs import model_cache
from fedgrid.testbed.runs.orchestrator import up
from fedgrid.testbed.runs.pipeline import run_to_dir
from fedgrid.testbed.runs.provenance import provenance
from fedgrid.testbed.runs.run_metrics import slip_text
from fedgrid.testbed.shells.workers import available_cpus
from fedgrid.testbed.tools import ray_sweep
from fedgrid.testbed.tools.jobs import job_result, start_job, stop_jobs
from fedgrid.testbed.tools.progress import Progress
from fedgrid.testbed.tools.report import make_report
from fedgrid.testbed.tools.seed_stats import estimate, paired

COLUMNS = (
    ("scenario", "scenario"),
    ("engine", "engine"),
    ("average_stability_time_s", "avg stability time (s)"),
    ("synchronous", "synchronous"),
    ("pole_slips", "pole slips"),
    ("worst_nadir", "worst nadir (rad/s)"),
    ("fallback_steps", "fallback steps"),
    ("fell_back", "generators that fell back"),
    ("rounds", "rounds"),
    ("partial_rounds", "partial rounds"),
    ("rounds_lost", "rounds lost"),
    ("messages_dropped", "messages dropped"),
    ("outages", "outages"),
    ("wall_s", "wall (s)"),
)


class ExperimentError(ValueError):
    pass


@dataclass
class Summary:
    out: Path
    rows: list[dict]
    markdown: str
    tables: list[dict] = field(default_factory=list)  # an experiment file's tables, cell by cell
    comparisons: list[dict] = field(default_factory=list)  # its paired comparisons over seeds

    @property
    def ok(self) -> bool:
        return all(r.get("status") == "ok" for r in self.rows)


def scenario_files(target: Path) -> list[Path]:
    if target.is_dir():
        files = sorted(target.glob("*.yaml"))
        if not files:
            raise ExperimentError(f"{target}: no scenario files (*.yaml)")
        return files
    if not target.exists():
        raise ExperimentError(f"{target}: no such file or directory")
    return [target]


def row_of(scenario: Scenario, metrics: dict, engine: str, wall_s: float) -> dict:
    """One summary row from a run's ``metrics.json`` content."""
    comm = metrics.get("communication", {})
    fallbacks = comm.get("fallbacks", {})
    training = comm.get("training")
    configured = scenario.federation.rounds if scenario.federation is not None else None
    return {
        "scenario": scenario.name,
        "status": "ok",
        "engine": engine,
        "average_stability_time_s": metrics["average_stability_time_s"],
        "synchronous": metrics["synchronous"],
        "pole_slips": slip_text(metrics),
        **derived_metrics(metrics, scenario.reference),
        "fell_back": " ".join(g for g, n in fallbacks.items() if n) or "-",
        "rounds": None if training is None else training["rounds"],
        "rounds_lost": None if training is None else configured - training["rounds"] + (0 if training["contiguous"] else 1),
        "outages": sum(1 for e in comm.get("outages", []) if e["kind"] in ("process_killed", "process_paused")),
        "wall_s": wall_s,
    }


DERIVED = ("worst_nadir", "fallback_steps", "partial_rounds", "messages_dropped")


def derived_metrics(metrics: dict, reference: str) -> dict:
    """The summary figures that are not a path of ``metrics.json`` (``DERIVED``): the worst
    nadir over the generators with an agent (rad/s), the steps under a fallback (all
    generators), the training rounds that closed without every client (None without
    training), the messages dropped on emulated links."""
    comm = metrics.get("communication", {})
    training = comm.get("training")
    gens = metrics["generators"]
    return {
        "worst_nadir": max(gens[g]["nadir"] for g in gens if g != reference),
        "fallback_steps": sum(comm.get("fallbacks", {}).values()),
        "partial_rounds": None if training is None else len(training["partial_rounds"]),
        "messages_dropped": sum(row.get("dropped", 0) for kinds in comm.get("links", {}).values() for row in kinds.values()),
    }


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:.2f}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)


def markdown_table(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(title for _, title in COLUMNS) + " |", "|" + " --- |" * len(COLUMNS)]
    for r in rows:
        if r.get("status") != "ok":
            lines.append(f"| {r['scenario']} | {r.get('engine', '-')} | failed: {r['status']} |" + " |" * (len(COLUMNS) - 3))
            continue
        lines.append("| " + " | ".join(_cell(r.get(key)) for key, _ in COLUMNS) + " |")
    return "\n".join(lines)


EXPERIMENT_KEYS = ("experiment", "description", "base", "variants", "tables", "seeds", "comparisons")
TABLE_KEYS = ("title", "rows", "columns", "value", "paper", "digits")
COMPARISON_KEYS = ("title", "axis", "a", "b", "value", "digits")


@dataclass
class Experiment:
    name: str
    description: str
    axes: dict[str, list[str]]  # axis -> labels, in order
    cells: list[tuple[dict[str, str], Scenario]]  # (label per axis, scenario), every seed of a cell in a row
    tables: list[dict]
    seeds: tuple[int, ...] | None = None  # None: one run per cell with the base's seed
    comparisons: list[dict] = field(default_factory=list)

    def run_name(self, labels: dict[str, str], seed: int | None = None) -> str:
        """The run of a cell (and seed): ``<experiment>_<label>_<label>[_s<seed>]``."""
        return "_".join([self.name, *(labels[a] for a in self.axes)]) + ("" if seed is None else f"_s{seed}")

    def seed_runs(self, labels: dict[str, str]) -> list[str]:
        """The runs of a cell, one per seed (one without seeds)."""
        return [self.run_name(labels, s) for s in self.seeds] if self.seeds else [self.run_name(labels)]


def parse_seeds(raw, where: str) -> tuple[int, ...]:
    """``seeds: N`` (0..N-1) or a list of distinct integers."""
    if isinstance(raw, int) and not isinstance(raw, bool) and raw >= 1:
        return tuple(range(raw))
    if isinstance(raw, list) and raw and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in raw) \
            and len(set(raw)) == len(raw):
        return tuple(raw)
    raise ExperimentError(f"{where}: seeds: expected a count >= 1 or a list of distinct integers >= 0, found {raw!r}")


def deep_merge(base: dict, over: dict) -> dict:
    """``over`` on top of ``base`` (mappings merged key by key, ``None`` deletes)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if v is None:
            out.pop(k, None)
        elif isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def is_experiment_file(path: Path) -> bool:
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return False
    return isinstance(raw, dict) and "experiment" in raw


def load_experiment(path: Path) -> Experiment:
    """Read and check an experiment file and every scenario of its grid (ExperimentError)."""
    raw = yaml.safe_load(path.read_text())
    problems = [f"{path}: unknown key {k!r} (known: {', '.join(EXPERIMENT_KEYS)})" for k in raw if k not in EXPERIMENT_KEYS]
    name = raw.get("experiment")
    if not isinstance(name, str) or not name.strip():
        problems.append(f"{path}: experiment: expected a name")
    base = raw.get("base", {})
    folder = path.parent  # a relative grid.case is a folder relative to the file that names it
    if isinstance(base, str):
        folder = (path.parent / base).parent
        try:
            base = yaml.safe_load((path.parent / base).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ExperimentError(f"{path}: base: cannot read the scenario {base!r} ({type(exc).__name__}: {exc})") from None
    variants = raw.get("variants") or {}
    if not isinstance(base, dict) or not isinstance(variants, dict) or not all(
            isinstance(labels, dict) and labels and all(isinstance(o, (dict, str)) for o in labels.values())
            for labels in variants.values()):
        problems.append(f"{path}: base must be a scenario mapping (or file) and variants a mapping of axes to labels to "
                        "overrides (each a mapping, or the path of a scenario file)")
    if problems:
        raise ExperimentError("\n".join(problems))
    folders = {}  # a variant given as a scenario file: its folder resolves the file's relative paths
    for labels in variants.values():
        for label, over in labels.items():
            if isinstance(over, str):
                try:
                    labels[label] = yaml.safe_load((path.parent / over).read_text())
                except (OSError, yaml.YAMLError) as exc:
                    raise ExperimentError(f"{path}: variant {label}: cannot read the scenario {over!r} "
                                          f"({type(exc).__name__}: {exc})") from None
                if not isinstance(labels[label], dict):
                    raise ExperimentError(f"{path}: variant {label}: {over} is not a scenario mapping")
                folders[id(labels[label])] = (path.parent / over).parent
    axes = {axis: [str(label) for label in labels] for axis, labels in variants.items()}
    seeds = parse_seeds(raw["seeds"], str(path)) if "seeds" in raw else None
    exp = Experiment(name, raw.get("description", ""), axes, [], raw.get("tables") or [], seeds,
                     raw.get("comparisons") or [])
    for combo in itertools.product(*(list(labels.items()) for labels in variants.values())):
        labels = {axis: str(label) for axis, (label, _) in zip(variants, combo)}
        merged, where = base, folder
        for _, over in combo:
            merged, where = deep_merge(merged, over), folders.get(id(over), where)
        for seed in seeds or (None,):
            one = {**merged, "name": exp.run_name(labels, seed), **({} if seed is None else {"seed": seed})}
            try:
                exp.cells.append((labels, parse_scenario(one, source=f"{path} {labels}", base=where)))
            except ScenarioError as exc:
                problems.append(str(exc))
    tables = raw.get("tables") or []
    for i, t in enumerate(tables):
        where = f"{path}: tables[{i}]"
        if not isinstance(t, dict) or any(k not in TABLE_KEYS for k in t) or not {"rows", "columns", "value"} <= t.keys():
            problems.append(f"{where}: expected a mapping with rows, columns, value (and title, paper, digits)")
            continue
        used = [t[k] for k in ("rows", "columns") if isinstance(t[k], str)]
        if any(a not in axes for a in used) or set(used) != set(axes):
            problems.append(f"{where}: rows and columns must name every axis ({', '.join(axes)}) or list labels")
    for i, c in enumerate(exp.comparisons):
        where = f"{path}: comparisons[{i}]"
        if not isinstance(c, dict) or any(k not in COMPARISON_KEYS for k in c) or not {"axis", "a", "b", "value"} <= c.keys():
            problems.append(f"{where}: expected a mapping with axis, a, b, value (and title, digits)")
        elif c["axis"] not in axes or str(c["a"]) not in axes[c["axis"]] or str(c["b"]) not in axes[c["axis"]]:
            problems.append(f"{where}: axis must be one of {', '.join(axes)} and a, b two of its labels")
        elif seeds is None or len(seeds) < 2:
            problems.append(f"{where}: a paired comparison needs seeds (at least 2)")
    if problems:
        raise ExperimentError("\n".join(problems))
    return exp


def metric_value(metrics: dict, path: str, reference: str):
    """A value of ``metrics.json`` by dotted path; ``top.<field>.<n>``: the n-th generator with
    an agent (all but ``reference``: G2..G10 on IEEE 39) by that per-generator field (largest
    first) as (generator, value, hops to the fault); ``pole_slips``: who slipped poles, and how
    many (``none`` when synchronous); a name of ``DERIVED``: that summary figure."""
    if path == "pole_slips":
        return slip_text(metrics)
    if path in DERIVED:
        return derived_metrics(metrics, reference)[path]
    parts = path.split(".")
    if parts[0] == "top" and len(parts) == 3:
        gens = {g: v for g, v in metrics["generators"].items() if g != reference}
        ranked = sorted(gens, key=lambda g: -gens[g][parts[1]])
        g = ranked[int(parts[2]) - 1]
        return (g, gens[g][parts[1]], gens[g]["hops"])
    v = metrics
    for part in parts:
        v = v[part]
    return v


def _value_text(v, digits: int) -> str:
    if isinstance(v, tuple):
        return f"{v[0]} {_value_text(v[1], digits)} ({v[2]} hops)"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:.{digits}f}"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return "-" if v is None else str(v)


def _cell_values(exp: Experiment, labels: dict, path: str, metrics_by_cell: dict, reference: dict) -> list:
    """The value at ``path`` of every seed's run of a cell (None: failed or not there)."""
    out = []
    for name in exp.seed_runs(labels):
        m = metrics_by_cell.get(name)
        try:
            out.append(None if m is None else metric_value(m, path, reference[name]))
        except (KeyError, IndexError, TypeError, ValueError):
            out.append(None)
    return out


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _seed_cell(exp: Experiment, labels: dict, path: str, values: list, metrics_by_cell: dict, digits: int) -> dict:
    """A table cell over seeds: mean and interval of the numbers, counts, per-seed values."""
    runs = exp.seed_runs(labels)
    ran = [metrics_by_cell.get(n) for n in runs]
    sync = sum(1 for m in ran if m is not None and m.get("synchronous"))
    n = len(runs)
    cell = {"per_seed": dict(zip((str(s) for s in exp.seeds), values)), "synchronous": sync, "seeds": n,
            "failed": sum(1 for m in ran if m is None)}
    if all(_is_number(v) for v in values if v is not None) and any(v is not None for v in values):
        est = estimate(v for v in values if v is not None)
        word = "settled" if "stability_time" in path else "finite"
        cell.update(here=est.mean, ci95=est.half, finite=est.n)
        text = est.value_text(digits) + f" · {est.n}/{n} {word} · {sync}/{n} sync"
    else:
        text = "; ".join(_value_text(v, digits) for v in values)
        cell["here"] = None
    cell["here_text"] = text + (f" · {cell['failed']} failed" if cell["failed"] else "")
    return cell


def experiment_tables(exp: Experiment, metrics_by_cell: dict[str, dict | None]) -> list[dict]:
    """Each table of ``exp`` as {title, rows, columns, cells: [[{here, paper, ...}]]}; with
    seeds each cell also has ``ci95``, ``finite``, ``synchronous``, ``seeds``, ``per_seed``."""
    out = []
    reference = {sc.name: sc.reference for _, sc in exp.cells}
    for t in exp.tables:
        rows = exp.axes[t["rows"]] if isinstance(t["rows"], str) else [str(r) for r in t["rows"]]
        cols = exp.axes[t["columns"]] if isinstance(t["columns"], str) else [str(c) for c in t["columns"]]
        digits = int(t.get("digits", 1))
        grid = []
        for r in rows:
            line = []
            for j, c in enumerate(cols):
                labels = {}
                if isinstance(t["rows"], str):
                    labels[t["rows"]] = r
                if isinstance(t["columns"], str):
                    labels[t["columns"]] = c
                path = t["value"].format(row=r, col=c)
                values = _cell_values(exp, labels, path, metrics_by_cell, reference)
                paper = (t.get("paper") or {}).get(r)
                paper = paper[j] if isinstance(paper, list) and j < len(paper) else None
                if exp.seeds:
                    cell = _seed_cell(exp, labels, path, values, metrics_by_cell, digits)
                else:
                    failed = metrics_by_cell.get(exp.run_name(labels)) is None
                    cell = {"here": values[0], "here_text": "failed" if failed else _value_text(values[0], digits)}
                line.append({**cell, "paper": paper})
            grid.append(line)
        out.append({"title": t.get("title", t["value"]), "rows": rows, "columns": cols, "cells": grid})
    return out


def experiment_comparisons(exp: Experiment, metrics_by_cell: dict[str, dict | None]) -> list[dict]:
    """Each paired comparison: per combination of the other axes' labels, the mean
    difference a - b over the seeds, its 95 % interval, and whether it is a finding."""
    reference = {sc.name: sc.reference for _, sc in exp.cells}
    out = []
    for c in exp.comparisons:
        axis, a, b, digits = c["axis"], str(c["a"]), str(c["b"]), int(c.get("digits", 1))
        others = [x for x in exp.axes if x != axis]
        rows = []
        for combo in itertools.product(*(exp.axes[x] for x in others)):
            base = dict(zip(others, combo))
            va = _cell_values(exp, {**base, axis: a}, c["value"], metrics_by_cell, reference)
            vb = _cell_values(exp, {**base, axis: b}, c["value"], metrics_by_cell, reference)
            est = paired(va, vb)  # failed runs (None) and texts are not finite numbers: left out
            rows.append({"row": " ".join(combo) or "all", "mean": est.mean, "ci95": est.half, "pairs": est.n,
                         "seeds": len(va), "finding": est.excludes_zero, "a": va, "b": vb,
                         "text": "-" if est.mean is None else est.value_text(digits)})
        out.append({"title": c.get("title", f"{a} - {b}: {c['value']}"), "axis": axis, "a": a, "b": b,
                    "value": c["value"], "rows": rows})
    return out


def comparison_markdown(comp: dict) -> str:
    lines = [f"### {comp['title']}", "", f"| | {comp['a']} - {comp['b']} (mean ± 95 % CI) | pairs | finding |",
             "|---|---|---|---|"]
    for r in comp["rows"]:
        lines.append(f"| {r['row']} | {r['text']} | {r['pairs']}/{r['seeds']} | {'yes' if r['finding'] else 'no'} |")
    return "\n".join(lines) + ("\n\nPaired over the same seeds (both finite); a finding only where the 95 % "
                               "interval (Student t) excludes zero.\n")


def table_markdown(table: dict) -> str:
    lines = [f"### {table['title']}", "", "| | " + " | ".join(table["columns"]) + " |",
             "|---|" + "---|" * len(table["columns"])]
    for r, line in zip(table["rows"], table["cells"]):
        cells = [c["here_text"] + ("" if c["paper"] is None else f" / {c['paper']}") for c in line]
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    has_paper = any(c["paper"] is not None for line in table["cells"] for c in line)
    seeded = any("seeds" in c for line in table["cells"] for c in line)
    numeric = any("ci95" in c for line in table["cells"] for c in line)
    if seeded and numeric:
        note = ("Each cell: mean ± 95 % CI (Student t) over the seeds with a finite value · how many · how many "
                "stayed synchronous" + (", / the paper's value" if has_paper else "") + ".\n")
    elif seeded:
        note = "Each cell: the value of each seed, in seed order.\n"
    else:
        note = "Each cell: here / paper.\n" if has_paper else ""
    return "\n".join(lines) + "\n\n" + note if note else "\n".join(lines) + "\n"


def run_cell(sc: Scenario, run_dir: Path, cache: Path, models: dict, say=print,
             progress: bool = True) -> tuple[dict, dict | None]:
    """One scenario of an experiment into ``run_dir``: (its summary row, its metrics or None).
    With ``testbed up`` when it scripts process outages, otherwise in one process. A failure
    is the row's status; Ctrl-C raises KeyboardInterrupt (after up stopped its processes)."""
    engine = "up" if sc.outages else "run"
    t0 = time.perf_counter()
    try:
        if engine == "up":
            result = up(sc, run_dir, progress=Progress(sc, sys.stdout) if progress else None, cache=cache)
            if result.code == 130:  # Ctrl-C: up has stopped its processes; so does the experiment
                raise KeyboardInterrupt
            if result.code != 0:
                return {"scenario": sc.name, "engine": engine, "status": result.reason or f"exit {result.code}"}, None
            metrics = result.metrics
        else:
            if sc.case not in models:
                models[sc.case] = grid_model(sc)
            metrics = run_to_dir(sc, run_dir, models[sc.case], say=say, cache=cache)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # one failed scenario must not lose the others' results
        return {"scenario": sc.name, "engine": engine, "status": f"{type(exc).__name__}: {exc}"}, None
    row = row_of(sc, metrics, engine, time.perf_counter() - t0)
    try:
        make_report(run_dir)
    except Exception as exc:  # the run stands without its figures
        say(f"no report for {run_dir}: {type(exc).__name__}: {exc}")
    return row, metrics


def _run_serial(pairs, out: Path, cache: Path, say, rows: list, metrics_by_cell: dict) -> bool:
    """One scenario after another; True if interrupted."""
    models: dict[str, object] = {}  # by case: every scenario of one case shares its grid model
    for f, sc in pairs:
        say(f"== {sc.name} ({f}, testbed {'up' if sc.outages else 'run'})")
        try:
            row, metrics = run_cell(sc, out / sc.name, cache, models, say)
        except KeyboardInterrupt:
            rows.append({"scenario": sc.name, "engine": "up" if sc.outages else "run", "status": "interrupted"})
            return True
        rows.append(row)
        metrics_by_cell[sc.name] = metrics
    return False


def _engine(sc: Scenario) -> str:
    return "up" if sc.outages else "run"


def _run_parallel(scenarios: list[Scenario], out: Path, cache: Path, jobs: int, say, rows: list,
                  metrics_by_cell: dict) -> bool:
    """Up to ``jobs`` scenarios at once, each a job process (``testbed.tools.jobs``, in its
    own session, stopped by its PID); each ``up`` has its own router port and run id.
    Rows come back in the experiment's order. Ctrl-C (or SIGTERM) stops every job (SIGTERM,
    then SIGKILL after a grace period) and returns True with what finished."""
    queue = list(scenarios)
    running: dict[str, subprocess.Popen] = {}
    by_name: dict[str, dict] = {}
    interrupted = False
    old_term = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        while queue or running:
            while queue and len(running) < jobs:
                sc = queue.pop(0)
                (out / sc.name).mkdir(parents=True, exist_ok=True)
                write_scenario(out / sc.name, sc.to_dict())
                running[sc.name] = start_job(out / sc.name, cache, available_cpus() // jobs)
                say(f"== {sc.name} started (testbed {_engine(sc)}; {len(running)} running)")
            for name, proc in list(running.items()):
                if proc.poll() is not None:
                    del running[name]
                    by_name[name], metrics_by_cell[name] = job_result(out / name, name, proc.returncode)
                    say(f"== {name}: {by_name[name]['status']}")
            time.sleep(0.2)
    except KeyboardInterrupt:
        interrupted = True
        stop_jobs(list(running.values()))
        engines = {sc.name: _engine(sc) for sc in scenarios}
        by_name.update({name: {"scenario": name, "engine": engines[name], "status": "interrupted"} for name in running})
    finally:
        signal.signal(signal.SIGTERM, old_term)
    rows += [by_name[sc.name] for sc in scenarios if sc.name in by_name]
    return interrupted


def _run_on_ray(ray, scenarios: list[Scenario], out: Path, cache: Path, say, rows: list,
                metrics_by_cell: dict) -> bool:
    """Every scenario as a task on the connected Ray cluster (``testbed.tools.ray_sweep``);
    rows in the experiment's order; True if interrupted."""
    by_name: dict[str, dict] = {}
    engines = {sc.name: _engine(sc) for sc in scenarios}

    def finished(name: str, code: int | None) -> None:
        if code is None:
            by_name[name] = {"scenario": name, "engine": engines[name], "status": "interrupted"}
            return
        by_name[name], metrics_by_cell[name] = job_result(out / name, name, code)
        say(f"== {name}: {by_name[name]['status']}")

    interrupted = ray_sweep.run_sweep(ray, scenarios, out, cache, say, finished)
    rows += [by_name[sc.name] for sc in scenarios if sc.name in by_name]
    return interrupted


def run_experiment(target: Path, out: Path | None = None, say=print, jobs: int = 1, ray: str | None = None) -> Summary:
    """Run and tabulate ``target`` (see the module docstring); ``jobs`` > 1: that many runs at
    once on this machine; ``ray``: every run a task on the Ray cluster at that address."""
    exp = load_experiment(target) if target.is_file() and is_experiment_file(target) else None
    if exp is not None:
        files = [target] * len(exp.cells)
        scenarios = [sc for _, sc in exp.cells]
    else:
        files = scenario_files(target)
        scenarios, problems = [], []
        for f in files:
            try:
                scenarios.append(load_scenario(f))
            except ScenarioError as exc:
                problems.append(str(exc))
        if problems:
            raise ExperimentError("\n".join(problems))
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ExperimentError(f"{target}: scenario names must differ (they name the run directories): {names}")
    try:
        cluster = ray_sweep.connect(ray) if ray is not None else None
    except ray_sweep.RayUnavailable as exc:
        raise ExperimentError(str(exc)) from exc
    try:
        return _run_and_summarize(target, exp, files, scenarios, out, say, jobs, cluster, ray)
    finally:
        if cluster is not None:
            cluster.shutdown()  # the driver's connection; the cluster stays


def _run_and_summarize(target: Path, exp, files, scenarios, out, say, jobs, cluster, address) -> Summary:
    # the model cache: the one of testbed run / up (logs/cache) by default, or DIR/cache with --out DIR
    cache = model_cache.cache_in(Path("logs") if out is None else out)
    out = out or default_run_dir(target.stem if target.is_file() else target.name, Path("logs") / "experiments")
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    metrics_by_cell: dict[str, dict | None] = {sc.name: None for sc in scenarios}
    if cluster is not None:
        interrupted = _run_on_ray(cluster, scenarios, out, cache, say, rows, metrics_by_cell)
    elif jobs > 1:
        interrupted = _run_parallel(scenarios, out, cache, jobs, say, rows, metrics_by_cell)
    else:
        interrupted = _run_serial(list(zip(files, scenarios)), out, cache, say, rows, metrics_by_cell)
    table = markdown_table(rows)
    tables = experiment_tables(exp, metrics_by_cell) if exp is not None else []
    comparisons = experiment_comparisons(exp, metrics_by_cell) if exp is not None else []
    head = f"# Experiment {exp.name if exp else target}\n\n" + (f"{exp.description}\n\n" if exp and exp.description else "")
    if exp is not None and exp.seeds:
        head += f"Seeds: {', '.join(map(str, exp.seeds))} ({len(exp.seeds)} per cell).\n\n"
    text = head + "".join(table_markdown(t) + "\n" for t in tables) + "".join(comparison_markdown(c) + "\n" for c in comparisons)
    text += f"## Runs\n\nOne row per scenario; run directories under `{out}`.\n\n{table}\n"
    (out / "summary.md").write_text(text)
    (out / "summary.json").write_text(json.dumps(_json_safe({
        "target": str(target), "provenance": provenance(),
        "runner": {"ray": address} if cluster is not None else {"jobs": jobs}, "seeds": list(exp.seeds) if exp and exp.seeds else None,
        "rows": rows, "tables": tables, "comparisons": comparisons}), indent=1) + "\n")
    if interrupted:  # what finished is summarized; the scenarios not started never ran
        done = sum(1 for r in rows if r.get("status") != "interrupted")
        say(f"interrupted: {done} of {len(scenarios)} scenarios finished; summary: {out / 'summary.md'}")
        raise KeyboardInterrupt
    return Summary(out, rows, "".join(table_markdown(t) + "\n" for t in tables)
                   + "".join(comparison_markdown(c) + "\n" for c in comparisons) + table, tables, comparisons)
