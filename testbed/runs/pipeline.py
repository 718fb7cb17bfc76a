"""``testbed run`` in one process: the phase driver (``phases``) with the in-process shell.

Phase outputs in the run directory, written by the same functions as under ``testbed up``
(``rundir``): ``training/`` (the training run's scenario,
trajectory, events, ``plant_result.json`` and ``data/<Gi>.npz`` per agent),
``fl_rounds.jsonl``, ``checkpoint.npz``, ``model.npz``; then the execution's files. The
recorded data go from the collect phase to the train phase in memory (the files are the
record).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from fedgrid.agents.features import LocalData
from fedgrid.plant.model import GridModel
from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.names import Phase, gen_of
from fedgrid.testbed.contracts.protocol import Role
from fedgrid.testbed.contracts.rundir import finish_collect, take_run_events, write_role_outputs, write_scenario
from fedgrid.testbed.contracts.scenario import Scenario, grid_model
from fedgrid.testbed.runs.phases import drive
from fedgrid.testbed.runs.run_metrics import finish_run_dir
from fedgrid.testbed.shells.inprocess import run_phase
from fedgrid.testbed.shells.workers import train_workers, worker_pool


@dataclass
class InProcessPhases:
    """The in-process shell of the phase driver: each phase's roles in this process, their
    outputs written as the Zenoh shell writes them."""

    scenario: Scenario
    out: Path
    model: GridModel
    say: Callable[[str], None] = lambda line: None
    stats: dict[str, dict] = field(default_factory=dict)  # every role's counters (train/<role> for training)
    data: dict[str, LocalData] = field(default_factory=dict)  # the collect phase's recordings, by generator
    disturbed: list[str] = field(default_factory=list)  # nothing disturbs a run in one process

    def run_phase(self, phase: str, training_run: int = 0) -> None:
        sc, out = self.scenario, self.out
        if phase == Phase.COLLECT:
            run = sc.training_scenario(training_run)
            self.say(f"collect: training run {run.name} ({sc.training.horizon:g} s, CPFL at every generator)")
            roles, _ = run_phase(sc, Phase.COLLECT, self.model, workdir=out, training_run=training_run)
            self._outputs(Phase.COLLECT, roles, append=training_run > 0)
            finish_collect(out, run.to_dict())
        elif phase == Phase.TRAIN:
            self.say(f"train: {sc.federation.rounds} rounds of {sc.federation.strategy}")
            roles, shell = _train_single_threaded(sc, self.model, out, self.data)
            self._outputs(Phase.TRAIN, roles)
            self.stats.update({f"train/{name}": role.stats() for name, role in roles.items()})
            for _, line in shell.notes:
                self.say(line)
        else:
            roles, _ = run_phase(sc, Phase.EXECUTE, self.model, workdir=out)
            self._outputs(Phase.EXECUTE, roles)
            self.stats.update({name: role.stats() for name, role in roles.items()})

    def _outputs(self, phase: str, roles: dict[str, Role], append: bool = False) -> None:
        """Every role's end-of-phase files, as each node writes its own (their events were
        recorded as they were emitted). A recording agent's data go to ``data``, after those
        of the earlier training runs with ``append`` (the same concatenation as the merged
        files)."""
        for name, role in roles.items():
            data = write_role_outputs(self.out, phase, name, role.outputs())
            if data is not None:
                gen = gen_of(name)
                self.data[gen] = LocalData.concat([self.data[gen], data]) if append else data


def _train_single_threaded(scenario: Scenario, model: GridModel, out: Path, data: dict[str, LocalData]):
    """The train phase: the clients of a round train at once on ``train_workers`` processes
    (the training kernel, ``agents.train_kernel``, runs on one thread); the model is the
    same bit for bit with any number."""
    with worker_pool(train_workers(len(scenario.federation.clients))) as pool:
        return run_phase(scenario, Phase.TRAIN, model, workdir=out, pool=pool, data=data)


def run_pipeline(scenario: Scenario, out: Path, model: GridModel | None = None, retrain: bool = False,
                 say=lambda line: None, cache: Path | None = None,
                 events: list[Event] | None = None) -> InProcessPhases:
    """Every phase of ``scenario`` in this process (``phases.drive``); the driver's events
    (the model's source) go to ``events``."""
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
    events: list[Event] = []
    result = run_pipeline(scenario, out, model, retrain=retrain, say=say, cache=cache, events=events)
    return finish_run_dir(out, scenario, model.case, take_run_events(out, events), result.stats, cache)
