"""What an experiment writes: its runs' rows (``summary.md``'s run table), its tables and
paired comparisons over seeds, and ``summary.md`` / ``summary.json`` (``write_summary``).

A row has, per scenario: the average stability time and synchrony, the worst nadir, the
fallback steps and which generators fell back (runs of neighbours in the case's order:
``G1..G24, G26..G46``), the training rounds (with partial
participation, and lost: configured but not recorded), the messages dropped on emulated
links, the outages, and the wall time; a run that is the same as another seed's
(``reuse``) says so (``same_as``, ``(= name)`` in ``summary.md``) and has no wall time. A table cell is ``here / paper`` where the paper has a
number; with seeds it is the mean with its Student t 95 % interval over the seeds with a
finite value, how many seeds gave one (settled, for a stability time) and how many stayed
synchronous (``seed_stats``); the per-seed values are in ``summary.json``. A paired
comparison gives, for every combination of the other axes' labels, the mean difference
a - b over the seeds where both are finite, its 95 % interval, and ``finding: yes`` only when
the interval excludes zero. Units: s, rad/s, steps, as in ``metrics.json``.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from fedgrid.testbed.contracts.rundir import _json_safe
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.runs.provenance import provenance
from fedgrid.testbed.runs.run_metrics import generator_runs, slip_text
from fedgrid.testbed.tools.experiment.file_format import Experiment
from fedgrid.testbed.tools.seed_stats import estimate, paired

SUMMARY_MD = "summary.md"  # OUT/: the run table, the tables, the comparisons
SUMMARY_JSON = "summary.json"  # OUT/: the rows, their metrics by run, the tables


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
        "fell_back": generator_runs([g for g, n in fallbacks.items() if n], scenario.generators) or "-",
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
        same = f" (= {r['same_as']})" if r.get("same_as") else ""  # the same run as another seed's
        lines.append("| " + " | ".join(_cell(r.get(key)) + (same if key == "scenario" else "") for key, _ in COLUMNS)
                     + " |")
    return "\n".join(lines)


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
            "failed": sum(1 for m in ran if m is None),
            "per_seed_synchronous": {str(s): None if m is None else bool(m.get("synchronous"))
                                     for s, m in zip(exp.seeds, ran)}}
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
        rows = exp.axes[t.rows] if isinstance(t.rows, str) else list(t.rows)
        cols = exp.axes[t.columns] if isinstance(t.columns, str) else list(t.columns)
        digits = t.digits
        grid = []
        for r in rows:
            line = []
            for j, c in enumerate(cols):
                labels = dict(t.where)
                if isinstance(t.rows, str):
                    labels[t.rows] = r
                if isinstance(t.columns, str):
                    labels[t.columns] = c
                path = t.value.format(row=r, col=c)
                values = _cell_values(exp, labels, path, metrics_by_cell, reference)
                paper = (t.paper or {}).get(r)
                paper = paper[j] if isinstance(paper, list) and j < len(paper) else None
                if exp.seeds:
                    cell = _seed_cell(exp, labels, path, values, metrics_by_cell, digits)
                else:
                    failed = metrics_by_cell.get(exp.run_name(labels)) is None
                    cell = {"here": values[0], "here_text": "failed" if failed else _value_text(values[0], digits)}
                line.append({**cell, "paper": paper})
            grid.append(line)
        out.append({"title": t.title, "rows": rows, "columns": cols, "cells": grid,
                    "rows_axis": t.rows if isinstance(t.rows, str) else None,  # None: labels, every row the same runs
                    "columns_axis": t.columns if isinstance(t.columns, str) else None})
    return out


def experiment_comparisons(exp: Experiment, metrics_by_cell: dict[str, dict | None]) -> list[dict]:
    """Each paired comparison: per combination of the other axes' labels, the mean
    difference a - b over the seeds, its 95 % interval, and whether it is a finding."""
    reference = {sc.name: sc.reference for _, sc in exp.cells}
    out = []
    for c in exp.comparisons:
        axis, a, b, digits = c.axis, c.a, c.b, c.digits
        others = [x for x in exp.axes if x != axis]
        rows = []
        for combo in itertools.product(*(exp.axes[x] for x in others)):
            base = dict(zip(others, combo))
            va = _cell_values(exp, {**base, axis: a}, c.value, metrics_by_cell, reference)
            vb = _cell_values(exp, {**base, axis: b}, c.value, metrics_by_cell, reference)
            est = paired(va, vb)  # failed runs (None) and texts are not finite numbers: left out
            rows.append({"row": " ".join(combo) or "all", "mean": est.mean, "ci95": est.half, "pairs": est.n,
                         "seeds": len(va), "finding": est.excludes_zero, "a": va, "b": vb,
                         "text": "-" if est.mean is None else est.value_text(digits)})
        out.append({"title": c.title, "axis": axis, "a": a, "b": b, "value": c.value, "rows": rows})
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


def write_summary(out: Path, target: Path, exp: Experiment | None, rows: list[dict],
                  metrics_by_cell: dict[str, dict | None], runner: dict) -> Summary:
    """``out/summary.md`` and ``out/summary.json`` of the runs (``rows``, their metrics by run
    name; ``runner``: ``{"jobs": N}`` or ``{"ray": address}``); the summary to print."""
    table = markdown_table(rows)
    tables = experiment_tables(exp, metrics_by_cell) if exp is not None else []
    comparisons = experiment_comparisons(exp, metrics_by_cell) if exp is not None else []
    head = f"# Experiment {exp.name if exp else target}\n\n" + (f"{exp.description}\n\n" if exp and exp.description else "")
    if exp is not None and exp.seeds:
        head += f"Seeds: {', '.join(map(str, exp.seeds))} ({len(exp.seeds)} per cell).\n\n"
    text = head + "".join(table_markdown(t) + "\n" for t in tables) + "".join(comparison_markdown(c) + "\n" for c in comparisons)
    text += f"## Runs\n\nOne row per scenario; run directories under `{out}`.\n\n{table}\n"
    (out / SUMMARY_MD).write_text(text)
    (out / SUMMARY_JSON).write_text(json.dumps(_json_safe({
        "target": str(target), "provenance": provenance(), "runner": runner,
        "seeds": list(exp.seeds) if exp and exp.seeds else None,
        "rows": rows, "tables": tables, "comparisons": comparisons}), indent=1) + "\n")
    return Summary(out, rows, "".join(table_markdown(t) + "\n" for t in tables)
                   + "".join(comparison_markdown(c) + "\n" for c in comparisons) + table, tables, comparisons)
