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
from fedgrid.agents.model_set import ModelSet
from fedgrid.agents.policy import ModelSpec, load_model_set, save_model
from fedgrid.plant.atomic_file import append_durably, atomic_path, write_atomic
from fedgrid.testbed.contracts.access import SECRETS_FILE, write_private
from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.names import PLANT, Phase, gen_of

# The run directory's names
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
ROUNDS_FILE = "fl_rounds.jsonl"  # one JSON line per closed round (server.rounds.RoundRecord), appended durably
CHECKPOINT_FILE = "checkpoint.npz"  # every model (ModelSet) and the round history after every round
MODEL_FILE = "model.npz"  # the final models (agents.policy's format, written by write_model)
TRAINING_DATA_DIR = "data"  # under training/: one <Gi>.npz per recording agent
TRAINING_RUN_PREFIX = "run"  # under training/: run1/, run2/, ... with several training faults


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


def data_path(run_dir: Path, gen: str) -> Path:
    """Where agent ``gen``'s recorded training samples are: ``training/data/<gen>.npz``."""
    return Path(run_dir) / TRAINING_DIR / TRAINING_DATA_DIR / f"{gen}.npz"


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
        merged[file.stem].save(data_path(run_dir, file.stem))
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


# --- what the roles leave (both shells write it here: node for its one role, pipeline for all) ----


class RoleEvents:
    """The events of one role in one phase, recorded as they are emitted (``take``): appended
    to ``role_events_file(out, phase, role)``, so that a role killed mid-phase keeps what it
    emitted. Without a run directory (``out`` None) nothing is written; ``take`` still hands
    out the new events (for the shell to publish). ``resume``: add to what an earlier process
    of the role recorded (the aggregator's ``--resume``); otherwise that is removed."""

    def __init__(self, out: Path | None, phase: str, role: str, resume: bool = False):
        self.file = role_events_file(out, phase, role) if out is not None else None
        self.taken = 0
        if self.file is not None and not resume:
            self.file.unlink(missing_ok=True)

    def take(self, events: list[Event]) -> list[Event]:
        """The events of ``events`` (a role's ``Role.events``, which only grows) since the
        last call, recorded."""
        if len(events) <= self.taken:
            return []
        new, self.taken = events[self.taken:], len(events)
        if self.file is not None:
            append_events(self.file, new)
        return new


def write_role_outputs(out: Path, phase: str, role: str, outputs: dict, started_wall: float | None = None,
                       rejected_wire: dict[str, int] | None = None) -> LocalData | None:
    """The end-of-phase files of role ``role`` from its ``Role.outputs()``: the plant's
    ``trajectory.npz`` and ``plant_result.json`` in the phase's directory (``training/`` in
    collect), a recording agent's ``training/data/<Gi>.npz``. The plant result adds the
    shell's ``started_wall`` (epoch s when it began stepping; None in one process) and
    ``rejected_wire`` (messages the shell refused, by reason). Returns a recording agent's
    data (the in-process train phase takes it from here), else None."""
    if role == PLANT:
        where = phase_dir(out, phase)
        write_trajectory(where, outputs["trajectory"])
        r = outputs["result"]
        write_plant_result(where, {"status": r["status"], "reason": r["reason"], "ended": r["ended"],
                                   "steps": r["steps"], "started_wall": started_wall,
                                   "rejected_wire": dict(rejected_wire or {}), "rejected_role": r["rejected_role"],
                                   "repeated_actions": dict(r["repeated_actions"])})
        return None
    data = outputs.get("training_data")
    if data is not None and phase == Phase.COLLECT and gen_of(role) is not None:
        data.save(data_path(out, gen_of(role)))
        return data
    return None


def write_model(run_dir: Path, spec: ModelSpec, params: dict[str, np.ndarray], meta: dict,
                models: ModelSet | None = None) -> None:
    """``model.npz``: the trained models, in ``agents.policy``'s format (``save_model``)."""
    save_model(Path(run_dir) / MODEL_FILE, spec, params, meta, models)


def read_model(run_dir: Path) -> tuple[ModelSpec, ModelSet, dict] | None:
    """(spec, every model, meta) of the run directory's ``model.npz``, None without one;
    ValueError if it does not fit its spec (``agents.policy.load_model_set``)."""
    path = Path(run_dir) / MODEL_FILE
    return load_model_set(path) if path.exists() else None


class RoundFiles:
    """The federated rounds' files in ``run_dir``: ``checkpoint.npz`` (written atomically and
    durably after every round, before its record line) and ``fl_rounds.jsonl`` (one line
    per closed round, appended durably). The content is ``server.rounds.FederatedRounds``'s;
    it hands this object what to write (``checkpoint``, ``append``, ``rewrite``) and reads
    the last checkpoint back (``read_checkpoint``)."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)

    @property
    def checkpoint_file(self) -> Path:
        return self.run_dir / CHECKPOINT_FILE

    def checkpoint(self, arrays: dict[str, np.ndarray]) -> None:
        with atomic_path(self.checkpoint_file, durable=True) as tmp:
            np.savez(tmp, **arrays)

    def append(self, record: dict) -> None:
        append_durably(self.run_dir / ROUNDS_FILE, json.dumps(record) + "\n")

    def rewrite(self, records: list[dict]) -> None:
        """``fl_rounds.jsonl`` made exactly ``records`` (a resumed training's checkpointed
        rounds); left alone when there is none and nothing to write."""
        file = self.run_dir / ROUNDS_FILE
        if records or file.exists():
            write_atomic(file, "".join(json.dumps(r) + "\n" for r in records), durable=True)

    def read_checkpoint(self) -> dict[str, np.ndarray] | None:
        """Every array of the last checkpoint, None without one."""
        if not self.checkpoint_file.exists():
            return None
        with np.load(self.checkpoint_file) as ck:
            return {k: ck[k] for k in ck.files}


TRAINED_FILES = (MODEL_FILE, ROUNDS_FILE)  # what a trained model is (what the model cache keeps of a run)
TRAINING_OUTPUTS = (CHECKPOINT_FILE, ROUNDS_FILE, MODEL_FILE)  # what a training leaves


def restore_trained(source: Path, run_dir: Path) -> None:
    """A trained model's files (``TRAINED_FILES``) copied from ``source`` (a model cache
    entry) into the run directory, each atomically."""
    for name in TRAINED_FILES:
        with atomic_path(Path(run_dir) / name) as tmp:
            shutil.copyfile(Path(source) / name, tmp)


def clear_training_outputs(run_dir: Path) -> None:
    """An earlier training's files removed, before a new training."""
    for name in TRAINING_OUTPUTS:
        (Path(run_dir) / name).unlink(missing_ok=True)


def write_secrets(run_dir: Path, text: str) -> Path:
    """``secrets.json`` (0600, atomically): the run's passwords, while it runs."""
    return write_private(Path(run_dir) / SECRETS_FILE, text)


def remove_secrets(run_dir: Path) -> None:
    (Path(run_dir) / SECRETS_FILE).unlink(missing_ok=True)


def write_scenario_text(path: Path, text: str) -> None:
    """``scenario.yaml`` as received (a launcher on another host is handed the resolved text)."""
    write_atomic(Path(path) / SCENARIO_FILE, text)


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
