"""The run directory: write it and read it back (docs/ARCHITECTURE.md, "Run directory").

``scenario.yaml`` (resolved), ``trajectory.npz``, ``metrics.json``, ``events.jsonl``, and
under ``testbed up`` one log per process in ``logs/``.
Infinity is written as the JSON string ``"inf"``.
"""

from __future__ import annotations

import json
import math
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml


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


def write_scenario(path: Path, scenario_dict: dict) -> None:
    path.mkdir(parents=True, exist_ok=True)
    (path / "scenario.yaml").write_text(yaml.safe_dump(scenario_dict, sort_keys=False))


def write_trajectory(path: Path, traj) -> None:
    path.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path / "trajectory.npz", t=traj.t, delta=traj.delta, omega=traj.omega, p_u=traj.p_u,
                        rocof=traj.rocof, source=traj.source, gens=np.array(traj.gens))


def write_events(file: Path, events: list[dict]) -> None:
    with open(file, "w") as fh:
        for ev in events:
            fh.write(json.dumps(_json_safe(ev)) + "\n")


def write_metrics(path: Path, metrics: dict) -> None:
    (path / "metrics.json").write_text(json.dumps(_json_safe(metrics), indent=2) + "\n")


def read_events(file: Path) -> list[dict]:
    return _json_restore([json.loads(line) for line in file.read_text().splitlines() if line.strip()])


@dataclass
class RunDir:
    """A run directory read back."""

    path: Path
    scenario: dict
    trajectory: dict[str, np.ndarray]
    metrics: dict
    events: list[dict]


TRAJECTORY_KEYS = ("t", "delta", "omega", "p_u", "rocof", "source", "gens")


class RunDirError(ValueError):
    """A run directory that is incomplete or damaged; the message names the file."""


def read_run_dir(path: str | Path) -> RunDir:
    path = Path(path)
    parts = {}
    readers = {"trajectory.npz": _read_trajectory, "scenario.yaml": lambda f: yaml.safe_load(f.read_text()),
               "metrics.json": lambda f: _json_restore(json.loads(f.read_text())), "events.jsonl": read_events}
    for name, read in readers.items():
        try:
            parts[name] = read(path / name)
        except FileNotFoundError:
            raise RunDirError(f"{path}: not a finished run directory (no {name})") from None
        except (OSError, ValueError, KeyError, yaml.YAMLError, zipfile.BadZipFile, EOFError) as exc:
            raise RunDirError(f"{path / name}: unreadable ({type(exc).__name__}: {exc})") from None
    missing = sorted(set(TRAJECTORY_KEYS) - set(parts["trajectory.npz"]))
    if missing:
        raise RunDirError(f"{path / 'trajectory.npz'}: unreadable (no {', '.join(missing)})")
    return RunDir(path, parts["scenario.yaml"], parts["trajectory.npz"], parts["metrics.json"], parts["events.jsonl"])


def _read_trajectory(file: Path) -> dict[str, np.ndarray]:
    with np.load(file) as npz:
        return {k: npz[k] for k in npz.files}
