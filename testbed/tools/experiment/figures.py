"""An experiment's figures, drawn from its tables over seeds (``OUT/figures/``).

- one figure per numeric table with seeds (``<n>_<title>.png``): a panel per label of the
  table's shorter axis (rows, or columns when there are fewer), the other axis along x, each
  seed's value a dot (hollow: that seed's run lost synchronism), the mean with its Student t
  95 % interval as a bar beside them, a seed whose value is not finite (a stability time that
  never came: ``inf``) a red cross on the panel's top edge; a log axis where a panel's values
  span more than ``LOG_SPAN``;
- ``synchronous.png``: for the experiment's first table over seeds, how many seeds stayed
  synchronous (no pole slip against the reference machine) in each cell, as a grid; rows (or
  columns) that are a list of more than ``SAME_RUNS_MAX`` labels rather than an axis (e.g. one
  per generator of NPCC: ``generators.{row}.nadir``) hold the same runs in every row, and are
  drawn as one.

Units are the tables' own (the value path's, e.g. s for a stability time). Pure drawing: it
reads the table dicts of ``summary.experiment_tables`` and writes PNG files, nothing else.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

FIGURES_DIR = "figures"  # OUT/figures/: the experiment's figures
SYNC_FIGURE = "synchronous.png"
DPI = 100
PANEL_IN = (11.0, 2.6)  # width, height of one row's panel (inches)
LOG_SPAN = 20.0  # a panel whose positive values span more than this factor gets a log axis
SAME_RUNS_MAX = 10  # the synchrony grid draws a list of more labels (the same runs in each) as one row or column


def _slug(title: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", title.lower()).strip("_")[:60] or "table"


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _numeric(table: dict) -> bool:
    """A table over seeds whose cells are numbers (a mean and interval), not texts."""
    return any("ci95" in c for line in table["cells"] for c in line)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _seed_panel(ax, table: dict, r: int) -> None:
    cols = table["columns"]
    top = max((v for c in table["cells"][r] for v in c["per_seed"].values() if _finite(v)), default=1.0)
    top = top * 1.08 if top > 0 else 1.0
    for j, cell in enumerate(table["cells"][r]):
        seeds = list(cell["per_seed"].items())
        sync = cell.get("per_seed_synchronous", {})
        for k, (seed, v) in enumerate(seeds):
            x = j - 0.3 + 0.3 * k / max(len(seeds) - 1, 1)  # the seeds left of the label, the mean right
            if _finite(v):
                hollow = sync.get(seed) is False
                ax.plot(x, v, "o", ms=4, mfc="none" if hollow else "#4c72b0", mec="#4c72b0")
            elif v is not None:
                ax.plot(x, top, "x", ms=5, color="#c44e52")
        if _finite(cell.get("here")):
            half = cell.get("ci95")
            ax.errorbar(j + 0.15, cell["here"], yerr=half if _finite(half) else None, fmt="_", ms=18, color="black",
                        capsize=3, lw=1)
    values = [v for c in table["cells"][r] for v in c["per_seed"].values() if _finite(v)]
    if values and min(values) > 0 and max(values) / min(values) > LOG_SPAN:
        ax.set_yscale("log")
    ax.set_xticks(range(len(cols)))
    ax.set_xticklabels(cols, rotation=30, ha="right", fontsize=8)
    ax.set_xlim(-0.6, len(cols) - 0.4)
    ax.set_ylabel(table["rows"][r])
    ax.grid(axis="y", alpha=0.3)


def _fewer_panels(table: dict) -> dict:
    """The table with rows and columns swapped when it has more rows than columns (a panel
    per label of the shorter axis)."""
    if len(table["rows"]) <= len(table["columns"]):
        return table
    cells = [[table["cells"][r][c] for r in range(len(table["rows"]))] for c in range(len(table["columns"]))]
    return {**table, "rows": table["columns"], "columns": table["rows"], "cells": cells}


def seed_figure(table: dict, path: Path) -> Path:
    """One table over seeds as a column of panels, one per label of its shorter axis (see
    the module doc)."""
    table = _fewer_panels(table)
    plt = _pyplot()
    n = len(table["rows"])
    fig, axes = plt.subplots(n, 1, figsize=(PANEL_IN[0], PANEL_IN[1] * n), dpi=DPI, squeeze=False)
    for r in range(n):
        _seed_panel(axes[r][0], table, r)
    axes[0][0].set_title(f"{table['title']}\n(dots: seeds, hollow: lost synchronism; bar: mean ± 95 % CI; "
                         "red x at the top: not finite)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def same_runs_collapsed(table: dict) -> dict:
    """The table with a list of more than ``SAME_RUNS_MAX`` row (column) labels that is not an
    axis reduced to its first row (column), labelled by how many it stands for: every row of
    such a list is a value of the same runs, and so has the same synchrony."""
    out = dict(table)
    if table.get("rows_axis", "") is None and len(table["rows"]) > SAME_RUNS_MAX:
        out["rows"] = [f"all {len(table['rows'])} rows (the same runs)"]
        out["cells"] = out["cells"][:1]
    if table.get("columns_axis", "") is None and len(table["columns"]) > SAME_RUNS_MAX:
        out["columns"] = [f"all {len(table['columns'])} columns (the same runs)"]
        out["cells"] = [line[:1] for line in out["cells"]]
    return out


def sync_figure(table: dict, path: Path) -> Path:
    """How many seeds of each cell stayed synchronous, as a grid (rows x columns; see
    ``same_runs_collapsed``)."""
    plt = _pyplot()
    table = same_runs_collapsed(table)
    rows, cols = table["rows"], table["columns"]
    counts = [[c.get("synchronous", 0) for c in line] for line in table["cells"]]
    seeds = max((c.get("seeds", 0) for line in table["cells"] for c in line), default=0)
    fig, ax = plt.subplots(figsize=(PANEL_IN[0], 0.5 * len(rows) + 1.6), dpi=DPI)
    ax.imshow(counts, cmap="RdYlGn", vmin=0, vmax=max(seeds, 1), aspect="auto")
    for i, line in enumerate(counts):
        for j, v in enumerate(line):
            ax.text(j, i, f"{v}/{seeds}", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(cols)))
    ax.set_xticklabels(cols, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels(rows)
    ax.set_title("Seeds that stayed synchronous (no pole slip against the reference machine)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_figures(out: Path, tables: list[dict]) -> list[Path]:
    """``out/figures/``: a figure per numeric table over seeds and the synchrony grid; the
    paths written (none for an experiment without seeds)."""
    seeded = [t for t in tables if any("per_seed" in c for line in t["cells"] for c in line)]
    if not seeded:
        return []
    folder = out / FIGURES_DIR
    folder.mkdir(parents=True, exist_ok=True)
    written = [seed_figure(t, folder / f"{i + 1}_{_slug(t['title'])}.png")
               for i, t in enumerate(tables) if t in seeded and _numeric(t)]
    written.append(sync_figure(seeded[0], folder / SYNC_FIGURE))
    return written
