"""The run directory: write it and read it back (docs/ARCHITECTURE.md, "Run directory").

``scenario.yaml`` (resolved), ``trajectory.npz``, ``metrics.json``, ``events.jsonl``, and
under ``testbed up`` one log per process in ``logs/``. Every file of it that both shells or
the tools share is written and read here, and only here; every write is atomic
(``plant.atomic_file``). Infinity is written as the JSON string ``"inf"``.

The phase outputs: the plant's ``trajectory.npz`` and ``plant_result.json`` in the phase's
directory (``phase_dir``: ``training/`` for the collect phase), and the events of every role
that emits them (the plant, the aggregator) in ``role_events/<phase>_<role>.jsonl``,
appended as they happen (a role killed mid-phase keeps what it emitted), merged into
``training/events.jsonl`` (``finish_collect``) and ``events.jsonl`` (``take_role_events``)
at the end. With several training faults (``training.faults``) each training run's outputs
are moved into ``training/run<k>/`` (k = 1, 2, ...: ``keep_training_run``) and every
agent's data set, its samples of all the runs in order, is ``training/data/<Gi>.npz``
(``merge_training_data``).
"""

from __future__ import annotations

import json
import math
import shutil
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from fedgrid.agents.features import LocalData
from fedgrid.plant.atomic_file import atomic_path, write_atomic
from fedgrid.server.rounds import CHECKPOINT_FILE as CHECKPOINT_FILE  # re-exported: readers import them from here
from fedgrid.server.rounds import MODEL_FILE as MODEL_FILE
from fedgrid.server.rounds import ROUNDS_FILE as ROUNDS_FILE
from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.names import Phase

# The run directory's names (the training outputs ROUNDS_FILE, CHECKPOINT_FILE and MODEL_FILE
# are server/rounds.py's: the aggregator writes them)
SCENARIO_FILE = "scenario.yaml"  # the resolved scenario
TRAJECTORY_FILE = "trajectory.npz"  # the plant's trajectory (TRAJECTORY_KEYS)
METRICS_FILE = "metrics.json"
EVENTS_FILE = "events.jsonl"  # one Event a line, by simulated time
PLANT_RESULT = "plant_result.json"  # how the plant's phase ended (write_plant_result)
TELEMETRY_FILE = "telemetry.json"  # testbed up: the last telemetry of every process
OUTCOME_FILE = "outcome.json"  # testbed up: the exit code and reason, hung processes, heartbeats
PROCESSES_FILE = "processes.json"  # testbed up: run id, router endpoint, phase, every PID
PROVENANCE_FILE = "provenance.json"  # what produced the run (testbed/runs/provenance.py)
TRAINING_DIR = "training"  # the collect phase's outputs (the training run)
LOGS_DIR = "logs"  # testbed up: one log per process (logs/<phase>/ for collect and train)
ROLE_EVENTS_DIR = "role_events"


def default_run_dir(name: str, root: Path = Path("logs")) -> Path:
    """``logs/<YYYYmmdd-HHMMSS>_<name>/``, with a numeric suffix if it exists."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
    path = root / f"{stamp}_{safe}"
    n = 1
    while path.exists():
        n += 1
        path = root / f"{stamp}_{safe}-{n}"
    return path


def _json_safe(value):
    if isinstance(value, Event):
        return _json_safe(value.to_json())
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def _json_restore(value):
    if value in ("inf", "-inf"):
        return math.inf if value == "inf" else -math.inf
    if isinstance(value, dict):
        return {k: _json_restore(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_restore(v) for v in value]
    return value


def phase_dir(run_dir: Path, phase: str) -> Path:
    """Where the plant of ``phase`` leaves its outputs: ``training/`` for the collect phase
    (the training run), the run directory otherwise."""
    return Path(run_dir) / TRAINING_DIR if phase == Phase.COLLECT else Path(run_dir)


def write_scenario(path: Path, scenario_dict: dict) -> None:
    write_atomic(Path(path) / SCENARIO_FILE, yaml.safe_dump(scenario_dict, sort_keys=False))


def write_trajectory(path: Path, traj) -> None:
    """``trajectory.npz`` (TRAJECTORY_KEYS; with ESS ratings also ESS_TRAJECTORY_KEYS)."""
    ess = {} if getattr(traj, "p_ess", None) is None else {k: getattr(traj, k) for k in ESS_TRAJECTORY_KEYS}
    with atomic_path(Path(path) / TRAJECTORY_FILE) as tmp:
        np.savez_compressed(tmp, t=traj.t, delta=traj.delta, omega=traj.omega, p_u=traj.p_u,
                            rocof=traj.rocof, source=traj.source, gens=np.array(traj.gens), **ess)


def _event_lines(events: list[Event]) -> str:
    return "".join(json.dumps(_json_safe(ev.to_json())) + "\n" for ev in events)


def write_events(file: Path, events: list[Event]) -> None:
    write_atomic(file, _event_lines(events))


def append_events(file: Path, events: list[Event]) -> None:
    """Add ``events`` to the end of ``file`` (created if missing)."""
    if events:
        Path(file).parent.mkdir(parents=True, exist_ok=True)
        with open(file, "a") as fh:
            fh.write(_event_lines(events))


def read_events(file: Path) -> list[Event]:
    return [Event.from_json(_json_restore(json.loads(line))) for line in Path(file).read_text().splitlines()
            if line.strip()]


def write_metrics(path: Path, metrics: dict) -> None:
    write_atomic(Path(path) / METRICS_FILE, json.dumps(_json_safe(metrics), indent=2) + "\n")


def read_metrics(path: Path) -> dict:
    """``metrics.json`` of a finished run (infinities restored)."""
    return _json_restore(json.loads((Path(path) / METRICS_FILE).read_text()))


def read_trajectory(path: Path) -> dict[str, np.ndarray]:
    """Every array of ``trajectory.npz`` in ``path`` (TRAJECTORY_KEYS)."""
    return _read_trajectory(Path(path) / TRAJECTORY_FILE)


def write_provenance(path: Path, doc: dict) -> None:
    write_atomic(Path(path) / PROVENANCE_FILE, json.dumps(doc, indent=1) + "\n")


def write_telemetry(path: Path, telemetry: dict) -> None:
    """``telemetry.json``: the last telemetry of every process by name (``<phase>/<role>``
    for collect and train)."""
    write_atomic(Path(path) / TELEMETRY_FILE, json.dumps(telemetry, indent=1, sort_keys=True) + "\n")


def read_telemetry(path: Path) -> dict:
    return json.loads((Path(path) / TELEMETRY_FILE).read_text())


def write_outcome(path: Path, doc: dict) -> None:
    write_atomic(Path(path) / OUTCOME_FILE, json.dumps(doc, indent=1) + "\n")


def read_outcome(path: Path) -> dict:
    """``outcome.json``; OSError or ValueError if it is missing or unreadable."""
    return json.loads((Path(path) / OUTCOME_FILE).read_text())


def write_processes(path: Path, info: dict) -> None:
    write_atomic(Path(path) / PROCESSES_FILE, json.dumps(info, indent=1) + "\n")


def read_processes(path: Path) -> dict | None:
    """``processes.json`` of a (running) run; None if there is none (yet) or it is unreadable."""
    try:
        return json.loads((Path(path) / PROCESSES_FILE).read_text())
    except (OSError, ValueError):
        return None


def logs_dir(run_dir: Path, phase: str) -> Path:
    """Where ``testbed up`` keeps the processes' logs of ``phase``: ``logs/``, ``logs/<phase>/``
    before the execution."""
    return Path(run_dir) / LOGS_DIR if phase == Phase.EXECUTE else Path(run_dir) / LOGS_DIR / phase


# --- phase outputs ---------------------------------------------------------------------------


def role_events_file(run_dir: Path, phase: str, role: str) -> Path:
    """Where role ``role`` appends the events it emits in ``phase`` (transient)."""
    return Path(run_dir) / ROLE_EVENTS_DIR / f"{phase}_{role.replace('/', '_')}.jsonl"


def take_role_events(run_dir: Path, phase: str) -> list[Event]:
    """The events the roles of ``phase`` emitted (role by role, in the order of their names),
    their files removed."""
    files = sorted(Path(run_dir).glob(f"{ROLE_EVENTS_DIR}/{phase}_*.jsonl"))
    events = [ev for f in files for ev in read_events(f)]
    for f in files:
        f.unlink()
    try:
        (Path(run_dir) / ROLE_EVENTS_DIR).rmdir()
    except OSError:  # none there, or another phase's still in it
        pass
    return events


def take_run_events(run_dir: Path, own: list[Event]) -> list[Event]:
    """The events of a finished run, for ``events.jsonl``: the roles' of the train and the
    execute phase (their files taken), then the command's own (``own``: the phase driver's,
    the orchestrator's). ``testbed run`` and ``testbed up`` both build them here."""
    return take_role_events(run_dir, Phase.TRAIN) + take_role_events(run_dir, Phase.EXECUTE) + own


def finish_collect(run_dir: Path, training_scenario: dict) -> None:
    """The training run's resolved scenario and events (its roles') next to its trajectory."""
    tdir = phase_dir(run_dir, Phase.COLLECT)
    write_scenario(tdir, training_scenario)
    write_events(tdir / EVENTS_FILE, take_role_events(run_dir, Phase.COLLECT))


TRAINING_DATA_DIR = "data"  # under training/: one <Gi>.npz per recording agent
TRAINING_RUN_PREFIX = "run"  # under training/: run1/, run2/, ... with several training faults


def training_run_dir(run_dir: Path, run: int) -> Path:
    """Where training run ``run`` (0-based) keeps its outputs when there are several:
    ``training/run<run + 1>/``."""
    return Path(run_dir) / TRAINING_DIR / f"{TRAINING_RUN_PREFIX}{run + 1}"


def keep_training_run(run_dir: Path, run: int) -> Path:
    """Move what the collect phase just left in ``training/`` (scenario, trajectory, events,
    plant result, ``data/``) into ``training_run_dir(run_dir, run)`` (replacing an earlier
    one); the other runs' folders stay."""
    tdir, dest = Path(run_dir) / TRAINING_DIR, training_run_dir(run_dir, run)
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for item in sorted(tdir.iterdir()):
        if item.is_dir() and item.name.startswith(TRAINING_RUN_PREFIX):
            continue
        item.rename(dest / item.name)
    return dest


def merge_training_data(run_dir: Path, runs: int) -> dict[str, LocalData]:
    """Every agent's data set of ``runs`` training runs: its samples of run 1, then run 2, ...
    (``LocalData.concat``), written to ``training/data/<Gi>.npz``; returned by generator."""
    first = training_run_dir(run_dir, 0) / TRAINING_DATA_DIR
    merged = {}
    for file in sorted(first.glob("*.npz")):
        parts = [LocalData.load(training_run_dir(run_dir, k) / TRAINING_DATA_DIR / file.name) for k in range(runs)]
        merged[file.stem] = LocalData.concat(parts)
        merged[file.stem].save(Path(run_dir) / TRAINING_DIR / TRAINING_DATA_DIR / file.name)
    return merged


def write_plant_result(path: Path, result: dict) -> None:
    """``plant_result.json``: ``status``, ``reason``, ``ended`` (why the run ended before its
    horizon, or null), ``steps``, ``started_wall`` (epoch s or null), ``rejected_wire``,
    ``rejected_role``, ``repeated_actions`` (per generator: actions for steps its agent had
    answered already, a flood's or a replay's)."""
    write_atomic(Path(path) / PLANT_RESULT, json.dumps(result) + "\n")


def read_plant_result(path: Path) -> dict:
    """The ``plant_result.json`` in ``path``; {} if there is none or it is unreadable."""
    try:
        doc = json.loads((Path(path) / PLANT_RESULT).read_text())
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def read_rounds(run_dir: Path) -> list[dict]:
    """The records of ``fl_rounds.jsonl`` (``round``, ``participants``, ``weights``,
    ``mean_local_loss``, ``rejected``), [] without the file."""
    return read_rounds_if_any(run_dir) or []


def read_rounds_if_any(run_dir: Path) -> list[dict] | None:
    """``read_rounds``, but None without the file (a run without training)."""
    try:
        text = (Path(run_dir) / ROUNDS_FILE).read_text()
    except FileNotFoundError:
        return None
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def rounds_done(run_dir: Path) -> int:
    """How many rounds ``fl_rounds.jsonl`` records (0 without the file)."""
    try:
        return (Path(run_dir) / ROUNDS_FILE).read_bytes().count(b"\n")
    except OSError:
        return 0


@dataclass
class RunDir:
    """A run directory read back."""

    path: Path
    scenario: dict
    trajectory: dict[str, np.ndarray]
    metrics: dict
    events: list[dict]


TRAJECTORY_KEYS = ("t", "delta", "omega", "p_u", "rocof", "source", "gens")
ESS_TRAJECTORY_KEYS = ("p_ess", "soc")  # only in the trajectory of a scenario with ESS ratings


class RunDirError(ValueError):
    """A run directory that is incomplete or damaged; the message names the file."""


def read_run_dir(path: str | Path) -> RunDir:
    path = Path(path)
    parts = {}
    readers = {TRAJECTORY_FILE: _read_trajectory, SCENARIO_FILE: lambda f: yaml.safe_load(f.read_text()),
               METRICS_FILE: lambda f: _json_restore(json.loads(f.read_text())), EVENTS_FILE: read_events}
    for name, read in readers.items():
        try:
            parts[name] = read(path / name)
        except FileNotFoundError:
            raise RunDirError(f"{path}: not a finished run directory (no {name})") from None
        except (OSError, ValueError, KeyError, yaml.YAMLError, zipfile.BadZipFile, EOFError) as exc:
            raise RunDirError(f"{path / name}: unreadable ({type(exc).__name__}: {exc})") from None
    missing = sorted(set(TRAJECTORY_KEYS) - set(parts[TRAJECTORY_FILE]))
    if missing:
        raise RunDirError(f"{path / TRAJECTORY_FILE}: unreadable (no {', '.join(missing)})")
    return RunDir(path, parts[SCENARIO_FILE], parts[TRAJECTORY_FILE], parts[METRICS_FILE], parts[EVENTS_FILE])


def _read_trajectory(file: Path) -> dict[str, np.ndarray]:
    with np.load(file) as npz:
        return {k: npz[k] for k in npz.files}
