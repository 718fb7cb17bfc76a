"""``testbed run`` in one process: the phase driver (``phases``) with the in-process shell.

Phase outputs in the run directory: ``training/`` (the training run's scenario, trajectory,
events, and ``data/<Gi>.npz`` per agent), ``fl_rounds.jsonl``, ``checkpoint.npz``,
``model.npz``; then the execution's files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from fedgrid.plant.model import GridModel
from fedgrid.testbed.contracts.rundir import write_events, write_scenario, write_trajectory
from fedgrid.testbed.contracts.scenario import Scenario, grid_model
from fedgrid.testbed.runs.phases import drive
from fedgrid.testbed.runs.run_metrics import finish_run_dir
from fedgrid.testbed.shells.inprocess import run_phase
from fedgrid.testbed.shells.phase_roles import data_path
from fedgrid.testbed.shells.workers import train_workers, worker_pool


@dataclass
class InProcessPhases:
    """The in-process shell of the phase driver: each phase's roles in this process, their
    outputs kept for the run directory."""

    scenario: Scenario
    out: Path
    model: GridModel
    say: Callable[[str], None] = lambda line: None
    plant: object = None  # the execution's plant role (trajectory, events)
    notes: list[tuple[str, str]] = field(default_factory=list)
    stats: dict[str, dict] = field(default_factory=dict)  # every role's counters (train/<role> for training)
    train_events: list[dict] = field(default_factory=list)  # the aggregator's (client_lost, client_back)
    disturbed: list[str] = field(default_factory=list)  # nothing disturbs a run in one process

    def run_phase(self, phase: str) -> None:
        sc, out = self.scenario, self.out
        if phase == "collect":
            self.say(f"collect: training run {sc.training_scenario().name} "
                     f"({sc.training.horizon:g} s, CPFL at every generator)")
            roles, _ = run_phase(sc, "collect", self.model, workdir=out)
            write_collect_outputs(out, sc, roles["plant"])
            for name, role in roles.items():
                if name.startswith("agent/"):
                    role.dataset().save(data_path(out, role.gen))
        elif phase == "train":
            self.say(f"train: {sc.federation.rounds} rounds of {sc.federation.strategy}")
            roles, shell = _train_single_threaded(sc, self.model, out)
            self.stats.update({f"train/{name}": role.stats() for name, role in roles.items()})
            self.notes += shell.notes
            self.train_events = list(roles["aggregator"].events)
            for _, line in shell.notes:
                self.say(line)
        else:
            roles, _ = run_phase(sc, "execute", self.model, workdir=out)
            self.plant = roles["plant"]
            self.stats.update({name: role.stats() for name, role in roles.items()})


def write_collect_outputs(out: Path, scenario: Scenario, plant_role) -> None:
    """The training run's scenario, trajectory and events under ``out/training``."""
    tdir = Path(out) / "training"
    write_scenario(tdir, scenario.training_scenario().to_dict())
    write_trajectory(tdir, plant_role.trajectory)
    write_events(tdir / "events.jsonl", plant_role.events)


def _train_single_threaded(scenario: Scenario, model: GridModel, out: Path):
    """The train phase with torch on one thread: its tiny batches run ~3x slower on two
    (measured: 2.8 vs 0.8 s per local epoch of 100k samples). The clients of a round train
    at once on ``train_workers`` processes (one thread each); the model is the same bit for
    bit with any number."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with worker_pool(train_workers(len(scenario.federation.clients))) as pool:
            return run_phase(scenario, "train", model, workdir=out, pool=pool)
    finally:
        torch.set_num_threads(threads)


def run_pipeline(scenario: Scenario, out: Path, model: GridModel | None = None, retrain: bool = False,
                 say=lambda line: None, cache: Path | None = None,
                 events: list[dict] | None = None) -> InProcessPhases:
    """Every phase of ``scenario`` in this process (``phases.drive``); the model events go
    to ``events``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    shell = InProcessPhases(scenario, out, model or grid_model(scenario), say)
    drive(scenario, out, shell, retrain=retrain, cache=cache, say=say,
          event=(events if events is not None else []).append)
    return shell


def run_to_dir(scenario: Scenario, out: Path, model: GridModel | None = None, retrain: bool = False,
               say=lambda line: None, cache: Path | None = None) -> dict:
    """``testbed run``: the pipeline, then the run directory completed; returns the metrics."""
    model = model or grid_model(scenario)
    out = Path(out)
    write_scenario(out, scenario.to_dict())
    events: list[dict] = []
    result = run_pipeline(scenario, out, model, retrain=retrain, say=say, cache=cache, events=events)
    write_trajectory(out, result.plant.trajectory)
    events += result.plant.events + result.train_events + [
        {"t": None, "step": None, "kind": "fl", "what": f"{role}: {line}"} for role, line in result.notes]
    return finish_run_dir(out, scenario, model.case, events, result.stats)
