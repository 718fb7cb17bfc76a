"""The cache of trained global models, keyed by a content hash of what determines them.

The key hashes (sha256 of canonical JSON): the training and federation sections, the seed,
the plant settings the training run uses (dt, damping, gains, activation, set-point, fault
impedance), the emulated faults of the aggregator's links (they decide who takes part in
which round), the data files of the scenario's case (``grid.case``), ``policy.MODEL_FORMAT`` (bumped when the training code
changes what it makes: an old cached model is then not found), and for a user's strategy (``module:Class``) the source of its
module. A second run with the same settings finds the model and skips collection and training; ``--retrain`` ignores the cache. The cache is
``<run dir parent>/cache/models/<key>/`` (``logs/cache/models/`` by default; ``testbed
experiment`` gives its own root) and holds
``model.npz``, ``fl_rounds.jsonl`` and ``key.json`` (what was hashed). A scenario with
process outages in training is never looked up: those runs exist to watch the training.
Concurrent runs that need one model (``testbed experiment --jobs N``) take ``locked``: the
first trains and stores it while the others wait, then find it.
"""

from __future__ import annotations

import fcntl
import hashlib
import inspect
import json
import shutil
import sys
from contextlib import contextmanager
from pathlib import Path

from fedgrid.agents.policy import MODEL_FORMAT
from fedgrid.plant.atomic_file import atomic_path
from fedgrid.plant.network import case_files
from fedgrid.server.strategies import REGISTRY as STRATEGIES
from fedgrid.server.strategies import resolve as resolve_strategy
from fedgrid.testbed.contracts.adversaries import TRAINING
from fedgrid.testbed.contracts.names import Phase
from fedgrid.testbed.contracts.rundir import MODEL_FILE, ROUNDS_FILE
from fedgrid.testbed.contracts.scenario import Scenario

CACHED_FILES = (MODEL_FILE, ROUNDS_FILE)


def key_material(scenario: Scenario) -> dict:
    td = scenario.to_dict()
    plant = {k: td["plant"][k] for k in ("dt", "damping", "alpha", "beta", "activation", "setpoint", "fault_impedance")}
    data = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in case_files(scenario.case)}
    out = {"format": MODEL_FORMAT, "seed": scenario.seed, "training": td["training"],
           "federation": td["federation"], "plant": plant, "data": data}
    fl_faults = [raw for f, raw in zip(scenario.network, td.get("network", [])) if f.rounds is not None]
    if fl_faults:
        out["fl_network"] = fl_faults
    liars = [raw for a, raw in zip(scenario.adversaries, td.get("adversaries", [])) if a.stage == TRAINING]
    if liars:  # a Byzantine client decides the model too
        out["adversaries"] = liars
    if scenario.federation.strategy not in STRATEGIES:  # a user's class: its code decides the model too
        source = inspect.getsource(sys.modules[resolve_strategy(scenario.federation.strategy).__module__])
        out["strategy_source_sha256"] = hashlib.sha256(source.encode()).hexdigest()
    return out


def model_key(scenario: Scenario) -> str:
    text = json.dumps(key_material(scenario), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@contextmanager
def locked(root: Path, scenario: Scenario):
    """Hold the cache's lock for ``scenario``'s model (``<root>/../locks/<key>.lock``, beside
    the models; an advisory ``flock``, released by the kernel if the holder dies)."""
    locks = Path(root).parent / "locks"
    locks.mkdir(parents=True, exist_ok=True)
    with open(locks / f"{model_key(scenario)}.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def cache_in(directory: Path) -> Path:
    """The cache kept in ``directory``: ``<directory>/cache/models``."""
    return Path(directory) / "cache" / "models"


def cache_root(run_dir: Path) -> Path:
    """The default cache of a run directory: the one kept in its parent."""
    return cache_in(Path(run_dir).resolve().parent)


def lookup(root: Path, scenario: Scenario) -> Path | None:
    """The cached model's directory under ``root``, or None (always for a scenario with
    training outages)."""
    if any(o.phase == Phase.TRAIN for o in scenario.outages):
        return None
    d = Path(root) / model_key(scenario)
    return d if all((d / f).exists() for f in CACHED_FILES) else None


def restore(cached: Path, run_dir: Path) -> None:
    """Copy a cached model into a run directory."""
    for f in CACHED_FILES:
        shutil.copyfile(cached / f, Path(run_dir) / f)


def store(root: Path, run_dir: Path, scenario: Scenario) -> Path:
    """Put a run directory's trained model into the cache under ``root`` (atomically: a
    reader sees all of it or nothing)."""
    final = Path(root) / model_key(scenario)
    with atomic_path(final, durable=True) as tmp:
        tmp.mkdir()
        for f in CACHED_FILES:
            shutil.copyfile(Path(run_dir) / f, tmp / f)
        (tmp / "key.json").write_text(json.dumps(key_material(scenario), indent=1, sort_keys=True) + "\n")
        if final.exists():
            shutil.rmtree(final)
    return final
