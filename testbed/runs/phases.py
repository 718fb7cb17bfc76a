"""The phases of a run, written once for both shells (``testbed run`` and ``testbed up``).

A scenario without a training section runs ``execute`` only. One with a training section
first looks for its global model in the model cache (``model_cache``): found, the model is
restored into the run directory and collection and training are skipped; not found (or
``retrain``), the files an earlier run may have left in the directory are removed, then
``collect`` (the training run, every agent recording its own data) and ``train`` (the
federated rounds) run, and the model is cached unless its training was disturbed (an
unscripted death or hang of a process: who took part in which round then depended on
wall-clock accidents). Then ``execute``.

Several training faults (``training.faults``): ``collect`` runs once per fault, one training
run after another, each from the same pre-fault equilibrium with its own clock (t from 0);
each run's outputs move to ``training/run<k>/`` and every agent's data set is its samples
of all the runs in the list's order (``rundir.merge_training_data``), one data set per
client. Separate runs rather than one run with the contingencies in sequence: each run's
samples then start from the operating point the deployed controller starts from, and no
run's tail is the next run's initial condition.

A shell is any object with ``run_phase(phase, training_run=0)`` (run one phase to its end,
writing its outputs into the run directory; in collect, training run ``training_run``) and ``disturbed`` (what disturbed the training, empty if
nothing did): ``testbed.runs.pipeline.InProcessPhases`` and
``testbed.runs.orchestrator.Run`` (one process group per phase).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.names import Phase
from fedgrid.testbed.contracts.rundir import (
    clear_training_outputs,
    keep_training_run,
    merge_training_data,
    restore_trained,
)
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.runs import model_cache


class PhaseShell(Protocol):
    disturbed: list[str]

    def run_phase(self, phase: str, training_run: int = 0) -> None: ...


def model_event(what: str) -> Event:
    return Event(0.0, 0, "model", what)


def drive(scenario: Scenario, out: Path, shell: PhaseShell, retrain: bool = False, cache: Path | None = None,
          say: Callable[[str], None] = lambda line: None,
          event: Callable[[Event], None] = lambda ev: None) -> str | None:
    """Run the phases of ``scenario`` in ``out`` with ``shell``. Returns where the global
    model came from: ``"trained"``, ``"cache"``, or None (no training section)."""
    source = None
    if scenario.training is not None:
        cache = cache or model_cache.cache_root(out)
        with model_cache.locked(cache, scenario):  # a concurrent run training this model: wait for it
            source = _model(scenario, out, shell, retrain, cache, say, event)
    shell.run_phase(Phase.EXECUTE)
    return source


def _model(scenario, out, shell, retrain, cache, say, event) -> str:
    cached = None if retrain else model_cache.lookup(cache, scenario)
    if cached is not None:
        restore_trained(cached, out)
        event(model_event(f"global model from the cache ({cached.name})"))
        say(f"global model from the cache ({cached.name}): collection and training skipped")
        return "cache"
    say("global model not in the cache: " + ("--retrain" if retrain else model_cache.miss_reason(cache, scenario)))
    clear_training_outputs(out)
    collect(scenario, out, shell)
    shell.run_phase(Phase.TRAIN)
    if shell.disturbed:
        say("the trained model is not cached: its training was disturbed (" + "; ".join(shell.disturbed[:3]) + ")")
    else:
        model_cache.store(cache, out, scenario)
    event(model_event("global model trained in this run"))
    return "trained"


def collect(scenario: Scenario, out: Path, shell: PhaseShell) -> None:
    """The collect phase: one training run (``training.fault``), or one per fault of
    ``training.faults``, their outputs kept in ``training/run<k>/`` and every agent's runs
    merged into its one data set ``training/data/<Gi>.npz``."""
    runs = len(scenario.training.runs)
    if runs == 1:
        shell.run_phase(Phase.COLLECT)
        return
    for k in range(runs):
        shell.run_phase(Phase.COLLECT, training_run=k)
        keep_training_run(out, k)
    merge_training_data(out, runs)
