"""The cache of trained global models, keyed by a content hash of what determines them.

The key hashes (sha256 of canonical JSON): the training and federation sections, the seed,
the plant settings the training run uses (dt, damping, gains, activation, set-point, fault
impedance), the emulated faults of the aggregator's links (they decide who takes part in
which round), the Byzantine clients, the data files of the scenario's case (``grid.case``),
the code that makes a model (``code``: the source hash of every fedgrid module the
collection, the training and the aggregation import, ``code_fingerprint.MODEL_ROOTS``: edit
a strategy, the labels, the features or the plant and the old model is not found), and for a
user's strategy (``module:Class``) the source of its module. A second run with the same
settings and code finds the model and skips collection and training; ``--retrain`` ignores
the cache. A miss says why in one line (``miss_reason``: what differs from the nearest
entry). The cache is ``<run dir parent>/cache/models/<key>/`` (``logs/cache/models/`` by
default; ``testbed experiment`` gives its own root) and holds ``model.npz``,
``fl_rounds.jsonl``, ``key.json`` (what was hashed) and ``provenance.json`` (the training
run's: scenario name, when, the code fingerprint, the machine). ``entries`` lists it,
``prune`` removes entries (``testbed cache list|prune``). A scenario with process outages in
training is never looked up: those runs exist to watch the training. Concurrent runs that
need one model (``testbed experiment --jobs N``) take ``locked``: the first trains and stores
it while the others wait, then find it.
"""

from __future__ import annotations

import fcntl
import hashlib
import inspect
import json
import shutil
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from fedgrid.agents.attacks import BUILT_IN as BUILT_IN_ATTACKS
from fedgrid.agents.attacks import resolve as resolve_attack
from fedgrid.plant.atomic_file import atomic_path
from fedgrid.plant.network import case_files
from fedgrid.server.strategies import REGISTRY as STRATEGIES
from fedgrid.server.strategies import resolve as resolve_strategy
from fedgrid.testbed.contracts.adversaries import TRAINING
from fedgrid.testbed.contracts.names import Phase
from fedgrid.testbed.contracts.rundir import TRAINED_FILES
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.runs.code_fingerprint import MODEL_ROOTS, changed_modules, code_modules, fingerprint
from fedgrid.testbed.runs.provenance import provenance

CACHED_FILES = TRAINED_FILES
KEY_FILE = "key.json"  # an entry's key material, as hashed
PROVENANCE_FILE = "provenance.json"  # the training run's provenance, with "scenario" and "stored"


def key_material(scenario: Scenario) -> dict:
    td = scenario.to_dict()
    plant = {k: td["plant"][k] for k in ("dt", "damping", "alpha", "beta", "activation", "setpoint", "fault_impedance")}
    plant.update({k: td["plant"][k] for k in ("washout_s", "washout_omega_s", "energy_filter") if td["plant"][k]})  # the teacher's options
    data = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in case_files(scenario.case)}
    out = {"seed": scenario.seed, "training": td["training"], "federation": td["federation"], "plant": plant,
           "data": data, "code": code_modules(MODEL_ROOTS)}
    fl_faults = [raw for f, raw in zip(scenario.network, td.get("network", [])) if f.rounds is not None]
    if fl_faults:
        out["fl_network"] = fl_faults
    liars = [raw for a, raw in zip(scenario.adversaries, td.get("adversaries", [])) if a.stage == TRAINING]
    if liars:  # a Byzantine client decides the model too
        out["adversaries"] = liars
        users = sorted({a.attack for a in scenario.adversaries if a.stage == TRAINING and a.attack not in BUILT_IN_ATTACKS})
        if users:  # a user's attack: its code decides the model too
            out["attack_source_sha256"] = {spec: hashlib.sha256(inspect.getsource(sys.modules[
                resolve_attack(spec).__module__]).encode()).hexdigest() for spec in users}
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
    with _lock(Path(root), model_key(scenario)):
        yield


@contextmanager
def _lock(root: Path, key: str):
    locks = root.parent / "locks"
    locks.mkdir(parents=True, exist_ok=True)
    with open(locks / f"{key}.lock", "a") as handle:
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


def store(root: Path, run_dir: Path, scenario: Scenario) -> Path:
    """Put a run directory's trained model into the cache under ``root`` (atomically: a
    reader sees all of it or nothing), with its ``key.json`` and ``provenance.json``."""
    final = Path(root) / model_key(scenario)
    material = key_material(scenario)
    made = {**provenance(), "scenario": scenario.name, "stored": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "code_fingerprint": fingerprint(material["code"])}
    with atomic_path(final, durable=True) as tmp:
        tmp.mkdir()
        for f in CACHED_FILES:
            shutil.copyfile(Path(run_dir) / f, tmp / f)
        (tmp / KEY_FILE).write_text(json.dumps(material, indent=1, sort_keys=True) + "\n")
        (tmp / PROVENANCE_FILE).write_text(json.dumps(made, indent=1, sort_keys=True) + "\n")
        if final.exists():
            shutil.rmtree(final)
    return final


@dataclass(frozen=True)
class Entry:
    """One cached model: its key (the folder's name), what was hashed (``material``; {} if
    ``key.json`` cannot be read), its training run's provenance ({} likewise), its size in
    bytes and whether it is complete (every file of ``CACHED_FILES``)."""

    path: Path
    material: dict
    made: dict
    size: int
    complete: bool

    @property
    def key(self) -> str:
        return self.path.name

    def current(self) -> bool:
        """Whether this entry was trained by the code installed now (its ``code`` map is
        today's): a stale entry can never be found again, only pruned."""
        return self.material.get("code") == code_modules(MODEL_ROOTS)


def _read_json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def entries(root: Path) -> list[Entry]:
    """Every entry under ``root``, newest first (by the time it was stored)."""
    root = Path(root)
    if not root.is_dir():
        return []
    out = []
    for d in root.iterdir():
        if not d.is_dir() or d.name.startswith("."):  # atomic_path's temporaries start with a dot
            continue
        size = sum(f.stat().st_size for f in d.rglob("*") if f.is_file())
        out.append(Entry(d, _read_json(d / KEY_FILE), _read_json(d / PROVENANCE_FILE), size,
                         all((d / f).exists() for f in CACHED_FILES)))
    return sorted(out, key=lambda e: (e.made.get("stored", ""), e.key), reverse=True)


def prune(root: Path, everything: bool = False) -> list[Entry]:
    """Remove the entries under ``root`` that cannot be found again (trained by other code,
    incomplete or unreadable), or all of them; each under its lock, so a run restoring it
    finishes first. Returns what was removed."""
    removed = []
    for e in entries(root):
        if everything or not e.complete or not e.current():
            with _lock(Path(root), e.key):
                shutil.rmtree(e.path, ignore_errors=True)
            removed.append(e)
    return removed


def _flat(value, prefix: str = "") -> dict:
    """A nested key material as {dotted path: leaf}; lists are leaves."""
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): value}


def _differences(old: dict, new: dict) -> list[str]:
    """What differs between two key materials, in words: the code's changed modules, then
    the other paths that differ (``training.rounds 20 -> 10``)."""
    out = []
    if old.get("code") != new.get("code"):
        files = changed_modules(old.get("code", {}), new.get("code", {}))
        out.append("the code changed (" + ", ".join(files[:3]) + (f" and {len(files) - 3} more" if len(files) > 3 else "")
                   + ")")
    a = _flat({k: v for k, v in old.items() if k != "code"})
    b = _flat({k: v for k, v in new.items() if k != "code"})
    for path in sorted(a.keys() | b.keys()):
        if a.get(path, "-") != b.get(path, "-"):
            out.append(f"{path} {json.dumps(a.get(path, '-'))} -> {json.dumps(b.get(path, '-'))}")
    return out


def miss_reason(root: Path, scenario: Scenario) -> str:
    """Why ``scenario``'s model is not under ``root``, in one line: the cache is empty, or
    what differs from the nearest entry (the one with the fewest differences; the newest of
    those), e.g. ``the code changed (server/strategies/iiwfedavg.py) since 3f2a... (f2_full_decentral, 2026-12-25)``."""
    material = key_material(scenario)
    found = [e for e in entries(root) if e.material]
    if not found:
        return f"no model in the cache ({root})"
    ranked = sorted(((len(_differences(e.material, material)), i, e) for i, e in enumerate(found)))
    n, _, nearest = ranked[0]
    diffs = _differences(nearest.material, material)
    if not diffs:
        return f"the entry {nearest.key} is incomplete"
    shown = "; ".join(diffs[:3]) + (f"; and {len(diffs) - 3} more" if len(diffs) > 3 else "")
    when = nearest.made.get("stored", "")[:10]
    return f"{shown} since the nearest entry {nearest.key} ({nearest.made.get('scenario', '?')}{', ' + when if when else ''})"
