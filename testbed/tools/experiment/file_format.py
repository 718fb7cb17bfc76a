"""The experiment file format: its schema (a ``Field`` table per section, as a scenario's) and
``load_experiment``, which checks the file and every scenario of its grid, with every problem
as one line ``FILE: path: expected ..., found ...`` (a scenario's format, through the same
machinery and the same YAML reader, which refuses duplicate keys).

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
        where: {fault: F2}                # optional: the axes that are neither rows nor columns, each at one label

Each variant is the base deep-merged with its labels' overrides (``null`` removes a key); an
override may be the path of a scenario file (relative to the experiment file), whose mapping
is the override, so that ``variants: {scenario: {a: ../resilience/a.yaml, ...}}`` without a
base runs a set of whole scenarios. A table's value may also name a summary figure that is
not a path of ``metrics.json``: ``worst_nadir``, ``fallback_steps``, ``partial_rounds``,
``messages_dropped`` (``summary.DERIVED``).

Seeds: ``seeds: 5`` (seeds 0..4) or ``seeds: [3, 7, 11]`` runs every cell once per seed (the
scenario's top-level ``seed``, from which the training and the link-fault draws derive),
named ``<cell>_s<seed>``. Paired comparisons need seeds::

    comparisons:
      - title: RoCoF (with - without), average stability time (s)
        axis: controller              # the axis whose two labels are compared, seed by seed
        a: IIW_RoCoF
        b: IIW_noRoCoF
        value: average_stability_time_s
        digits: 1
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from fedgrid.testbed.contracts.scenario import (
    INVALID,
    REQUIRED,
    Field,
    Problem,
    Scenario,
    ScenarioError,
    any_text,
    describe,
    integer,
    join_path,
    list_entries,
    parse_mapping,
    parse_scenario,
    read_yaml,
    text,
)


class ExperimentError(ValueError):
    """The experiment cannot run; the message has one line per problem."""


# ---------------------------------------------------------------------------------------------
# Value parsers of experiment files.

def seeds(v, path, problems):
    """``N`` (seeds 0..N-1) or a non-empty list of distinct integers >= 0."""
    if isinstance(v, int) and not isinstance(v, bool) and v >= 1:
        return tuple(range(v))
    if isinstance(v, list) and v and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v) \
            and len(set(v)) == len(v):
        return tuple(v)
    problems.append(Problem(path, "a count >= 1 or a list of distinct integers >= 0", describe(v)))
    return INVALID


def scenario_or_file(v, path, problems):
    """A scenario mapping, or the path of a scenario file (read by ``load_experiment``)."""
    if isinstance(v, dict) or (isinstance(v, str) and v.strip()):
        return v
    problems.append(Problem(path, "a scenario mapping or the path of a scenario file", describe(v)))
    return INVALID


def variants(v, path, problems):
    """``{axis: {label: override}}``, each axis with one label or more, each override a scenario
    mapping or the path of a scenario file; null: no axes."""
    if v is None:
        return {}
    if not isinstance(v, dict):
        problems.append(Problem(path, "a mapping of axes to labels to overrides", describe(v)))
        return INVALID
    n = len(problems)
    for axis, labels in v.items():
        if not isinstance(labels, dict) or not labels:
            problems.append(Problem(join_path(path, axis), "a non-empty mapping of labels to overrides", describe(labels)))
            continue
        for label, over in labels.items():
            scenario_or_file(over, join_path(join_path(path, axis), label), problems)
    return v if len(problems) == n else INVALID


def entries(v, path, problems):
    """A list section (each entry checked by ``load_experiment``); null: none."""
    return [] if v is None else v


def axis_or_labels(v, path, problems):
    """An axis (its name), or a non-empty list of labels (text or numbers)."""
    if isinstance(v, str) and v.strip():
        return v
    if isinstance(v, list) and v and all(isinstance(x, (str, int, float)) and not isinstance(x, bool) for x in v):
        return tuple(str(x) for x in v)
    problems.append(Problem(path, "an axis or a non-empty list of labels", describe(v)))
    return INVALID


def label(v, path, problems):
    """A label of an axis (text or a number, compared as text)."""
    if isinstance(v, (str, int, float)) and not isinstance(v, bool):
        return str(v)
    problems.append(Problem(path, "a label", describe(v)))
    return INVALID


def where_labels(v, path, problems):
    """A mapping of axes to one label each (checked against the axes by ``_tables``)."""
    if isinstance(v, dict) and v and all(isinstance(k, str) for k in v):
        out = {}
        for k, x in v.items():
            out[k] = label(x, f"{path}.{k}", problems)
        return INVALID if INVALID in out.values() else out
    problems.append(Problem(path, "a mapping of axes to one label each", describe(v)))
    return INVALID


def value_path(v, path, problems):
    """A path into metrics.json (or a summary figure), ``{row}`` and ``{col}`` filled in."""
    if isinstance(v, str) and v.strip():
        try:
            v.format(row="row", col="col")
            return v
        except (KeyError, IndexError, ValueError):
            pass
    problems.append(Problem(path, "a path into metrics.json (only {row} and {col} in braces)", describe(v)))
    return INVALID


def paper_values(v, path, problems):
    """null, or ``{row label: [the paper's value per column]}``."""
    if v is None:
        return None
    if isinstance(v, dict) and all(isinstance(row, list) for row in v.values()):
        return v
    problems.append(Problem(path, "a mapping of row labels to lists of the paper's values, in column order",
                            describe(v)))
    return INVALID


DIGITS = integer(0, "a whole number of digits >= 0")

# ---------------------------------------------------------------------------------------------
# The schema.

EXPERIMENT_FIELDS = {
    "experiment": Field(text, REQUIRED, "", "the experiment's name; its runs are <experiment>_<label>_<label>[_s<seed>]"),
    "description": Field(any_text, "", "", "free text, the summary's first paragraph"),
    "base": Field(scenario_or_file, {}, "", "the scenario every cell starts from: a mapping, or a scenario file's "
                  "path (relative to the experiment file)"),
    "variants": Field(variants, {}, "", "axes {axis: {label: override}}; a cell is one label per axis, the base "
                      "deep-merged with their overrides (null deletes a key); an override may be a scenario file's path"),
    "seeds": Field(seeds, None, "", "N (seeds 0..N-1) or a list of distinct seeds: every cell runs once per seed"),
    "tables": Field(entries, [], "", "tables of one value over the cells (see TABLE_FIELDS)"),
    "comparisons": Field(entries, [], "", "paired comparisons over the seeds (see COMPARISON_FIELDS)"),
}

TABLE_FIELDS = {
    "title": Field(text, None, "", "the table's heading (default: its value)"),
    "rows": Field(axis_or_labels, REQUIRED, "", "an axis, or a list of labels filled into the value as {row}"),
    "columns": Field(axis_or_labels, REQUIRED, "", "an axis, or a list of labels filled into the value as {col}"),
    "value": Field(value_path, REQUIRED, "", "a path into metrics.json ({row}, {col} filled in); top.<field>.<n>: "
                   "the n-th generator by that field; or a summary figure"),
    "paper": Field(paper_values, None, "", "the paper's values: {row label: [value per column]}; a cell shows here / paper"),
    "digits": Field(DIGITS, 1, "", "decimals of the cells"),
    "where": Field(where_labels, None, "", "the other axes, each held at one label: {axis: label}"),
}

COMPARISON_FIELDS = {
    "title": Field(text, None, "", "the comparison's heading (default: a - b: value)"),
    "axis": Field(text, REQUIRED, "", "the axis whose two labels are compared, seed by seed"),
    "a": Field(label, REQUIRED, "", "the first label"),
    "b": Field(label, REQUIRED, "", "the second label: the difference is a - b"),
    "value": Field(value_path, REQUIRED, "", "a path into metrics.json or a summary figure, as a table's"),
    "digits": Field(DIGITS, 1, "", "decimals of the differences"),
}


# ---------------------------------------------------------------------------------------------
# The checked experiment.

@dataclass(frozen=True)
class Table:
    """A table of one value: rows and columns each an axis (its name) or labels."""

    title: str
    rows: str | tuple[str, ...]
    columns: str | tuple[str, ...]
    value: str
    paper: dict | None
    digits: int
    where: dict[str, str] = field(default_factory=dict)  # the other axes, each at one label


@dataclass(frozen=True)
class Comparison:
    """A paired comparison of labels ``a`` and ``b`` of ``axis``, seed by seed."""

    title: str
    axis: str
    a: str
    b: str
    value: str
    digits: int


@dataclass
class Experiment:
    name: str
    description: str
    axes: dict[str, list[str]]  # axis -> labels, in order
    cells: list[tuple[dict[str, str], Scenario]]  # (label per axis, scenario), every seed of a cell in a row
    tables: list[Table]
    seeds: tuple[int, ...] | None = None  # None: one run per cell with the base's seed
    comparisons: list[Comparison] = field(default_factory=list)

    def run_name(self, labels: dict[str, str], seed: int | None = None) -> str:
        """The run of a cell (and seed): ``<experiment>_<label>_<label>[_s<seed>]``."""
        return "_".join([self.name, *(labels[a] for a in self.axes)]) + ("" if seed is None else f"_s{seed}")

    def seed_runs(self, labels: dict[str, str]) -> list[str]:
        """The runs of a cell, one per seed (one without seeds)."""
        return [self.run_name(labels, s) for s in self.seeds] if self.seeds else [self.run_name(labels)]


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
    """A mapping with ``experiment:`` (read leniently: a duplicate key is ``load_experiment``'s
    problem to report, not a reason to take the file for a scenario)."""
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return False
    return isinstance(raw, dict) and "experiment" in raw


def _scenario_file(folder: Path, rel: str, key: str, problems: list) -> Any:
    """The mapping of the scenario file ``rel`` (relative to ``folder``), or INVALID."""
    raw = read_yaml(folder / rel, key, "a readable scenario file", problems)
    if raw is not INVALID and not isinstance(raw, dict):
        problems.append(Problem(key, "a scenario file holding a mapping", f"'{rel}' holding {describe(raw)}"))
        return INVALID
    return raw


def load_experiment(path: Path) -> Experiment:
    """Read and check an experiment file and every scenario of its grid; raises
    ExperimentError with one line per problem (``path: key: expected ..., found ...``; a
    scenario's problem once, with the first cell that has it)."""
    path = Path(path)
    problems: list[Problem] = []
    raw = read_yaml(path, "(file)", "a readable experiment file", problems)
    top = None if raw is INVALID else parse_mapping(raw, "", EXPERIMENT_FIELDS, problems)
    if top is None or INVALID in (top["base"], top["variants"]):
        raise _error(path, problems)
    n = len(problems)
    folder, base = path.parent, top["base"]  # a relative grid.case is a folder relative to the file that names it
    if isinstance(base, str):
        folder, base = (path.parent / base).parent, _scenario_file(path.parent, base, "base", problems)
    folders = {}  # a variant given as a scenario file: its folder resolves the file's relative paths
    variants = {axis: dict(labels) for axis, labels in top["variants"].items()}
    for axis, labels in variants.items():
        for name, over in labels.items():
            if isinstance(over, str):
                labels[name] = _scenario_file(path.parent, over, f"variants.{axis}.{name}", problems)
                folders[id(labels[name])] = (path.parent / over).parent
    if len(problems) > n:  # a scenario file that cannot be read: its cells cannot be checked
        raise _error(path, problems)
    axes = {axis: [str(name) for name in labels] for axis, labels in variants.items()}
    seed_list = None if top["seeds"] is INVALID else top["seeds"]  # (an invalid one is a problem already)
    exp = Experiment(top["experiment"], top["description"], axes, [], [], seed_list)
    cell_problems: dict[Problem, list[str]] = {}  # a problem of the cells' scenarios -> the cells that have it
    for combo in itertools.product(*(list(labels.items()) for labels in variants.values())):
        labels = {axis: str(name) for axis, (name, _) in zip(variants, combo)}
        merged, where = base, folder
        for _, over in combo:
            merged, where = deep_merge(merged, over), folders.get(id(over), where)
        cell = "variant " + ", ".join(f"{a}={v}" for a, v in labels.items()) if labels else "base"
        for seed in seed_list or (None,):
            one = {**merged, "name": exp.run_name(labels, seed), **({} if seed is None else {"seed": seed})}
            try:
                exp.cells.append((labels, parse_scenario(one, source=str(path), base=where)))
            except ScenarioError as exc:
                for p in exc.problems:
                    cells = cell_problems.setdefault(p, [])
                    if cell not in cells:
                        cells.append(cell)
    exp.tables = _tables(top["tables"], axes, problems)
    exp.comparisons = _comparisons(top["comparisons"], axes, top["seeds"], problems)
    lines = [f"{path}: {p}" for p in problems]
    for p, cells in cell_problems.items():
        more = f" (and {len(cells) - 1} more)" if len(cells) > 1 else ""
        lines.append(f"{path}: {cells[0]}{more}: {p}")
    if lines:
        raise ExperimentError("\n".join(lines))
    return exp


def _error(path: Path, problems: list[Problem]) -> ExperimentError:
    return ExperimentError("\n".join(f"{path}: {p}" for p in problems))


def _tables(raw: Any, axes: dict[str, list[str]], problems: list) -> list[Table]:
    """Each table; rows and columns between them name every axis (the others list labels)."""
    out = []
    for path, t in list_entries(raw, "tables", TABLE_FIELDS, problems):
        n = len(problems)
        for key in ("rows", "columns"):
            if isinstance(t[key], str) and t[key] not in axes:
                problems.append(Problem(f"{path}.{key}", "an axis (" + (", ".join(map(str, axes)) or "none") + ") or a "
                                        "list of labels", describe(t[key])))
        where = t["where"] or {}
        for axis, lab in where.items():
            if axis not in axes or axis in (t["rows"], t["columns"]):
                problems.append(Problem(f"{path}.where.{axis}", "an axis that is neither the rows nor the columns ("
                                        + ", ".join(map(str, axes)) + ")", describe(axis)))
            elif lab not in axes[axis]:
                problems.append(Problem(f"{path}.where.{axis}", "one of " + ", ".join(axes[axis]), describe(lab)))
        named = {t[key] for key in ("rows", "columns") if isinstance(t[key], str)} | set(where)
        if len(problems) == n and named != set(axes):
            problems.append(Problem(path, f"rows, columns and where that between them name every axis ({', '.join(map(str, axes))})",
                                    "neither naming " + ", ".join(str(a) for a in axes if a not in named)))
        if len(problems) == n:
            out.append(Table(t["title"] or t["value"], t["rows"], t["columns"], t["value"], t["paper"], t["digits"],
                             dict(where)))
    return out


def _comparisons(raw: Any, axes: dict[str, list[str]], seed_list: Any, problems: list) -> list[Comparison]:
    """Each paired comparison: two labels of one axis, over seeds (at least 2)."""
    out = []
    for path, c in list_entries(raw, "comparisons", COMPARISON_FIELDS, problems):
        n = len(problems)
        if c["axis"] not in axes:
            problems.append(Problem(f"{path}.axis", "an axis (" + (", ".join(map(str, axes)) or "none") + ")",
                                    describe(c["axis"])))
        else:
            for key in ("a", "b"):
                if c[key] not in axes[c["axis"]]:
                    problems.append(Problem(f"{path}.{key}", f"a label of {c['axis']} ({', '.join(axes[c['axis']])})",
                                            describe(c[key])))
        if seed_list is not INVALID and (seed_list is None or len(seed_list) < 2):
            problems.append(Problem(path, "seeds: 2 or more (a paired comparison needs seeds)",
                                    "no seeds" if seed_list is None else "1 seed"))
        if len(problems) == n:
            out.append(Comparison(c["title"] or f"{c['a']} - {c['b']}: {c['value']}", c["axis"], c["a"], c["b"],
                                  c["value"], c["digits"]))
    return out
