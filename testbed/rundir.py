"""The run directory (DESIGN.md): write it and read it back.

``scenario.yaml`` (resolved), ``trajectory.npz``, ``metrics.json``, ``events.jsonl``.
Infinity is written as the JSON string ``"inf"``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from plant.metrics import rocof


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


def write_run_dir(path: Path, scenario_dict: dict, t, delta, omega, p_u, gens, metrics: dict, events: list[dict]) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "scenario.yaml").write_text(yaml.safe_dump(scenario_dict, sort_keys=False))
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    np.savez_compressed(path / "trajectory.npz", t=t, delta=delta, omega=omega, p_u=p_u,
                        rocof=rocof(omega, dt), gens=np.array(gens))
    (path / "metrics.json").write_text(json.dumps(_json_safe(metrics), indent=2) + "\n")
    with open(path / "events.jsonl", "w") as fh:
        for ev in events:
            fh.write(json.dumps(_json_safe(ev)) + "\n")
    return path


@dataclass
class RunDir:
    """A run directory read back."""

    path: Path
    scenario: dict
    trajectory: dict[str, np.ndarray]
    metrics: dict
    events: list[dict]


def read_run_dir(path: str | Path) -> RunDir:
    path = Path(path)
    with np.load(path / "trajectory.npz") as npz:
        traj = {k: npz[k] for k in npz.files}
    events = [json.loads(line) for line in (path / "events.jsonl").read_text().splitlines() if line.strip()]
    return RunDir(path, yaml.safe_load((path / "scenario.yaml").read_text()), traj,
                  _json_restore(json.loads((path / "metrics.json").read_text())), _json_restore(events))
