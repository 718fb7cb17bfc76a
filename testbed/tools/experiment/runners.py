"""``testbed experiment FILE_OR_DIR [--out DIR] [--jobs N | --ray ADDRESS]``: run a set of
scenarios and tabulate them.

The target is an experiment file (a mapping with ``experiment:``, ``file_format``), one
scenario file, or a directory of scenario files (``*.yaml``, in name order). Every file is
validated before anything runs. Each scenario runs, one after another (``_run_serial``; the
cells without a Byzantine FL client first, ``clean_first``; or
``--jobs N`` at once, each a job process: ``_run_parallel``, ``testbed.tools.jobs``; or
``--ray ADDRESS``, each a task on a Ray cluster: ``_run_on_ray``, ``testbed.tools.ray_sweep``),
into ``DIR/<scenario name>/`` (a complete run directory): with ``testbed up`` when it scripts
process outages (they need real processes), otherwise in one process (``testbed run``; the
two give the same trajectories). Trained models come from and go to the model cache: with
``--out DIR`` its own, ``DIR/cache/``; without, the one ``testbed run`` and ``testbed up``
use (``logs/cache/``), so a model trained once is not trained again. ``DIR/summary.md`` and
``DIR/summary.json`` (``summary``) hold one row per scenario and the file's tables;
``DIR/figures/`` (``figures``) draws the tables over seeds. A
scenario that fails gets its reason in the row and the others still run; Ctrl-C stops the
experiment (the running scenario's processes first) and leaves the summary of what finished.
Run again with the same ``--out DIR``, an interrupted experiment (Ctrl-C, SIGKILL, a reboot)
resumes: its finished runs are kept, the others run (``reuse.plan``), and the summary is the
one an uninterrupted experiment writes; cells that are one run under every seed run once
(``reuse.same_key``).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

from fedgrid.testbed.contracts.adversaries import TRAINING
from fedgrid.testbed.contracts.rundir import default_run_dir, read_metrics, write_scenario
from fedgrid.testbed.contracts.scenario import Scenario, ScenarioError, grid_model, load_scenario
from fedgrid.testbed.runs import model_cache
from fedgrid.testbed.runs.orchestrator import up
from fedgrid.testbed.runs.pipeline import run_to_dir
from fedgrid.testbed.shells.workers import available_cpus
from fedgrid.testbed.tools import ray_sweep
from fedgrid.testbed.tools.experiment import reuse
from fedgrid.testbed.tools.experiment.figures import write_figures
from fedgrid.testbed.tools.experiment.file_format import ExperimentError, is_experiment_file, load_experiment
from fedgrid.testbed.tools.experiment.summary import SUMMARY_MD, Summary, row_of, write_summary
from fedgrid.testbed.tools.jobs import job_result, start_job, stop_jobs
from fedgrid.testbed.tools.progress import Progress
from fedgrid.testbed.tools.report import make_report


def scenario_files(target: Path) -> list[Path]:
    if target.is_dir():
        files = sorted(target.glob("*.yaml"))
        if not files:
            raise ExperimentError(f"{target}: no scenario files (*.yaml)")
        return files
    if not target.exists():
        raise ExperimentError(f"{target}: no such file or directory")
    return [target]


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
    except Exception as exc:  # noqa: BLE001 (one failed scenario must not lose the others' results)
        return {"scenario": sc.name, "engine": engine, "status": f"{type(exc).__name__}: {exc}"}, None
    row = row_of(sc, metrics, engine, time.perf_counter() - t0)
    try:
        make_report(run_dir)
    except Exception as exc:  # noqa: BLE001 (the run stands without its figures)
        say(f"no report for {run_dir}: {type(exc).__name__}: {exc}")
    return row, metrics


def clean_first(scenarios: list[Scenario]) -> list[int]:
    """The order the cells run in: those without a Byzantine FL client first (their models
    are the clean ones an attacked cell's ``model_distance`` is measured against), otherwise
    the experiment's order."""
    return sorted(range(len(scenarios)), key=lambda i: any(a.stage == TRAINING for a in scenarios[i].adversaries))


def _run_serial(pairs, out: Path, cache: Path, say, rows: list, metrics_by_cell: dict) -> bool:
    """One scenario after another (``clean_first``); True if interrupted. The rows come
    back in the experiment's order."""
    done: list[dict] = []
    try:
        return _serial(pairs, out, cache, say, done, metrics_by_cell)
    finally:
        order = {sc.name: i for i, (_, sc) in enumerate(pairs)}
        rows += sorted(done, key=lambda r: order[r["scenario"]])


def _serial(pairs, out: Path, cache: Path, say, rows: list, metrics_by_cell: dict) -> bool:
    models: dict[str, object] = {}  # by case: every scenario of one case shares its grid model
    for f, sc in (pairs[i] for i in clean_first([sc for _, sc in pairs])):
        say(f"== {sc.name} ({f}, testbed {'up' if sc.outages else 'run'})")
        try:
            row, metrics = run_cell(sc, out / sc.name, cache, models, say)
        except KeyboardInterrupt:
            rows.append({"scenario": sc.name, "engine": "up" if sc.outages else "run", "status": "interrupted"})
            return True
        if row["status"] == "ok":
            reuse.mark_done(out / sc.name, sc, row)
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
    queue = [scenarios[i] for i in clean_first(scenarios)]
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


def _all_rows(out: Path, scenarios: list[Scenario], todo: reuse.Plan, ran: list[dict],
              metrics_by_cell: dict) -> list[dict]:
    """Every scenario's row in the experiment's order: the kept ones' (their metrics read
    back), the ones that ran, and the runs the same as another's (``reuse.link_same``, once
    that one finished ok). A scenario that did not run (interrupted first) has no row."""
    by_name = {r["scenario"]: r for r in ran}
    for name, row in todo.kept.items():
        by_name[name] = row
        metrics_by_cell[name] = read_metrics(out / name)
    for sc in scenarios:
        first = todo.same_as.get(sc.name)
        if first is None or sc.name in todo.kept or first not in by_name:
            continue
        row = by_name[first]
        if row.get("status") == "ok":
            by_name[sc.name] = reuse.link_same(out, sc, first, row)
            metrics_by_cell[sc.name] = metrics_by_cell[first]
        else:
            by_name[sc.name] = {**row, "scenario": sc.name, "same_as": first}
    return [by_name[sc.name] for sc in scenarios if sc.name in by_name]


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
    try:
        todo = reuse.plan(out, scenarios)
    except reuse.ResumeMismatch as exc:
        raise ExperimentError(str(exc)) from exc
    if todo.kept:
        say(f"resuming in {out}: {len(todo.kept)} of {len(scenarios)} runs finished already, kept")
    if todo.same_as:
        say(f"{len(todo.same_as)} runs are the same as another seed's (no random element): each runs once")
    ran: list[dict] = []
    metrics_by_cell: dict[str, dict | None] = {sc.name: None for sc in scenarios}
    names = {sc.name for sc in todo.run}
    pending = [(f, sc) for f, sc in zip(files, scenarios) if sc.name in names]
    if not pending:
        interrupted = False
    elif cluster is not None:
        interrupted = _run_on_ray(cluster, [sc for _, sc in pending], out, cache, say, ran, metrics_by_cell)
    elif jobs > 1:
        interrupted = _run_parallel([sc for _, sc in pending], out, cache, jobs, say, ran, metrics_by_cell)
    else:
        interrupted = _run_serial(pending, out, cache, say, ran, metrics_by_cell)
    rows = _all_rows(out, scenarios, todo, ran, metrics_by_cell)
    runner = {"ray": address} if cluster is not None else {"jobs": jobs}
    summary = write_summary(out, target, exp, rows, metrics_by_cell, runner)
    try:
        write_figures(out, summary.tables)
    except Exception as exc:  # noqa: BLE001 (the summary stands without its figures)
        say(f"experiment figures not drawn: {type(exc).__name__}: {exc}")
    if interrupted:  # what finished is summarized; the scenarios not started never ran
        done = sum(1 for r in rows if r.get("status") != "interrupted")
        say(f"interrupted: {done} of {len(scenarios)} scenarios finished; summary: {out / SUMMARY_MD}")
        raise KeyboardInterrupt
    return summary
