"""``testbed experiment FILE_OR_DIR [--out DIR]``: run a set of scenarios and tabulate them.

The target is one scenario file or a directory of them (``*.yaml``, in name order). Every
file is validated before anything runs. Each scenario runs one after another into
``DIR/<scenario name>/`` (a complete run directory): with ``testbed up`` when it scripts
process outages (they need real processes), otherwise in one process (``testbed run``; the
two give the same trajectories). Models are shared through the cache in ``DIR/cache/``.
``DIR/summary.md`` and ``DIR/summary.json`` hold one row per scenario: the average stability
time and synchrony, the worst nadir, the fallback steps and which generators fell back,
the training rounds (with partial participation, and lost: configured but not recorded),
the messages dropped on emulated links, the outages, and the wall time. A scenario that
fails gets its reason in the row and the others still run.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from testbed.rundir import _json_safe, default_run_dir
from testbed.scenario import Scenario, ScenarioError, load_scenario

COLUMNS = (
    ("scenario", "scenario"),
    ("engine", "engine"),
    ("average_stability_time_s", "avg stability time (s)"),
    ("synchronous", "synchronous"),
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
    dropped = sum(row.get("dropped", 0) for kinds in comm.get("links", {}).values() for row in kinds.values())
    gens = metrics["generators"]
    return {
        "scenario": scenario.name,
        "status": "ok",
        "engine": engine,
        "average_stability_time_s": metrics["average_stability_time_s"],
        "synchronous": metrics["synchronous"],
        "worst_nadir": max(gens[g]["nadir"] for g in gens if g != "G1"),
        "fallback_steps": sum(fallbacks.values()),
        "fell_back": " ".join(g for g, n in fallbacks.items() if n) or "-",
        "rounds": None if training is None else training["rounds"],
        "partial_rounds": None if training is None else len(training["partial_rounds"]),
        "rounds_lost": None if training is None else configured - training["rounds"] + (0 if training["contiguous"] else 1),
        "messages_dropped": dropped,
        "outages": sum(1 for e in comm.get("outages", []) if e["kind"] in ("process_killed", "process_paused")),
        "wall_s": wall_s,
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


def run_experiment(target: Path, out: Path | None = None, say=print) -> Summary:
    from plant.model import GridModel
    from testbed.orchestrator import up
    from testbed.pipeline import run_to_dir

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
    out = out or default_run_dir(target.stem if target.is_file() else target.name, Path("logs") / "experiments")
    out.mkdir(parents=True, exist_ok=True)
    model = GridModel.ieee39()
    rows = []
    for f, sc in zip(files, scenarios):
        engine = "up" if sc.outages else "run"
        say(f"== {sc.name} ({f}, testbed {engine})")
        t0 = time.perf_counter()
        run_dir = out / sc.name
        try:
            if engine == "up":
                result = up(sc, run_dir, progress_stream=sys.stdout)
                if result.code != 0:
                    rows.append({"scenario": sc.name, "engine": engine, "status": result.reason or f"exit {result.code}"})
                    continue
                metrics = result.metrics
            else:
                metrics = run_to_dir(sc, run_dir, model, say=say)
        except Exception as exc:  # one failed scenario must not lose the others' results
            rows.append({"scenario": sc.name, "engine": engine, "status": f"{type(exc).__name__}: {exc}"})
            continue
        rows.append(row_of(sc, metrics, engine, time.perf_counter() - t0))
        try:
            from testbed.report import make_report

            make_report(run_dir)
        except Exception as exc:  # the run stands without its figures
            say(f"no report for {run_dir}: {type(exc).__name__}: {exc}")
    table = markdown_table(rows)
    text = f"# Experiment {target}\n\nOne row per scenario; run directories under `{out}`.\n\n{table}\n"
    (out / "summary.md").write_text(text)
    (out / "summary.json").write_text(json.dumps(_json_safe({"target": str(target), "rows": rows}), indent=1) + "\n")
    return Summary(out, rows, table)
