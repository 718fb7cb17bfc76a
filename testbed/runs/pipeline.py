"""``testbed run``'s pipeline in one process: collect, train, execute (the in-process shell).

For a scenario with a training section: use the cached global model if there is one
(``model_cache``), else run the training scenario with every agent recording its own data
(``collect``), then the federated rounds (``train``), and cache the model; then execute the
scenario with the agents deploying it. Phase outputs in the run directory: ``training/``
(the training run's scenario, trajectory, events, and ``data/<Gi>.npz`` per agent),
``fl_rounds.jsonl``, ``checkpoint.npz``, ``model.npz``; then the execution's files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from fedgrid.plant.model import GridModel
from fedgrid.testbed.runs import model_cache
from fedgrid.testbed.shells.inprocess import run_phase
from fedgrid.testbed.shells.phase_roles import data_path
from fedgrid.testbed.contracts.rundir import finish_run_dir, write_events, write_scenario, write_trajectory
from fedgrid.testbed.contracts.scenario import Scenario


@dataclass
class PipelineResult:
    plant: object  # the execution's plant role (trajectory, events)
    model_source: str | None = None  # "trained", "cache" or None (no model)
    notes: list[tuple[str, str]] = field(default_factory=list)
    stats: dict[str, dict] = field(default_factory=dict)  # every role's counters (train/<role> for training)
    train_events: list[dict] = field(default_factory=list)  # the aggregator's (client_lost, client_back)


def write_collect_outputs(out: Path, scenario: Scenario, plant_role) -> None:
    """The training run's scenario, trajectory and events under ``out/training``."""
    tdir = Path(out) / "training"
    write_scenario(tdir, scenario.training_scenario().to_dict())
    write_trajectory(tdir, plant_role.trajectory)
    write_events(tdir / "events.jsonl", plant_role.events)


def _train_single_threaded(scenario: Scenario, model: GridModel, out: Path):
    """The train phase with torch on one thread: its tiny batches run ~3x slower on two
    (measured: 2.8 vs 0.8 s per local epoch of 100k samples)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return run_phase(scenario, "train", model, workdir=out)
    finally:
        torch.set_num_threads(threads)


def run_pipeline(scenario: Scenario, out: Path, model: GridModel | None = None, retrain: bool = False,
                 say=lambda line: None, cache: Path | None = None) -> PipelineResult:
    model = model or GridModel.ieee39()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = PipelineResult(None)
    if scenario.training is not None:
        cache = cache or model_cache.cache_root(out)
        cached = None if retrain else model_cache.lookup(cache, scenario)
        if cached is not None:
            model_cache.restore(cached, out)
            result.model_source = "cache"
            say(f"global model from the cache ({cached.name}): collection and training skipped")
        else:
            say(f"collect: training run {scenario.training_scenario().name} "
                f"({scenario.training.horizon:g} s, CPFL at every generator)")
            roles, _ = run_phase(scenario, "collect", model, workdir=out)
            write_collect_outputs(out, scenario, roles["plant"])
            for name, role in roles.items():
                if name.startswith("agent/"):
                    role.dataset().save(data_path(out, role.gen))
            say(f"train: {scenario.federation.rounds} rounds of {scenario.federation.strategy}")
            for stale in ("checkpoint.npz", "fl_rounds.jsonl", "model.npz"):  # an old run in --out
                (out / stale).unlink(missing_ok=True)
            train_roles, shell = _train_single_threaded(scenario, model, out)
            result.stats.update({f"train/{name}": role.stats() for name, role in train_roles.items()})
            result.notes += shell.notes
            result.train_events = list(train_roles["aggregator"].events)
            for _, line in shell.notes:
                say(line)
            model_cache.store(cache, out, scenario)
            result.model_source = "trained"
    roles, _ = run_phase(scenario, "execute", model, workdir=out)
    result.plant = roles["plant"]
    result.stats.update({name: role.stats() for name, role in roles.items()})
    return result


def run_to_dir(scenario: Scenario, out: Path, model: GridModel | None = None, retrain: bool = False,
               say=lambda line: None, cache: Path | None = None) -> dict:
    """``testbed run``: the pipeline, then the run directory completed; returns the metrics."""
    model = model or GridModel.ieee39()
    out = Path(out)
    write_scenario(out, scenario.to_dict())
    result = run_pipeline(scenario, out, model, retrain=retrain, say=say, cache=cache)
    write_trajectory(out, result.plant.trajectory)
    events = result.plant.events + result.train_events + [{"t": None, "step": None, "kind": "fl", "what": f"{role}: {line}"}
                                                          for role, line in result.notes]
    if result.model_source:
        events.insert(0, {"t": 0.0, "step": 0, "kind": "model", "what": f"global model: {result.model_source}"})
    return finish_run_dir(out, scenario, model.case, events, result.stats)
