"""A tiny whole pipeline (collect, train, execute) through ``testbed run``'s code path
(``runs.pipeline.run_to_dir``, in one process, clients trained in it), and the sha256 of
what it makes: every agent's recorded data, the model, the execution's trajectory and its
metrics, and the golden training's model hash. ``python tests/support/portable_pipeline.py
OUT`` prints them as JSON: ``tests/system/test_portable_bits.py`` runs it under other
OpenBLAS cores and libm/numpy CPU variants and compares with the hashes fixed there. Run as
a script (its folder first on ``sys.path``), it imports ``golden`` and ``scenarios`` as
plain modules, not through ``tests.support`` (whose ``__init__`` loads the process helpers
and the orchestrator: seconds of start-up this run does not need).

The scenario: ``short_training`` (F1 training with IIWFedAvg, F2 under ``nn``) cut to 4 s of
collection, one local epoch of a [4, 8, 1] model, 2 rounds, 5 s of execution (F2's fault,
clearing and line trip; G1 under CPFL, G2..G10 under the learned model).
"""

import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

from fedgrid.agents.policy import load_model, params_sha256
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.runs.pipeline import run_to_dir
from fedgrid.testbed.shells.workers import WORKERS_ENV

if __package__:
    from tests.support.golden import golden_hash
    from tests.support.scenarios import short_training
else:  # run as a script
    from golden import golden_hash

    from scenarios import short_training


def tiny_scenario() -> dict:
    return short_training("portable_pipeline", horizon=5.0, training={"horizon": 4.0, "epochs": 1})


def _arrays_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with np.load(path) as f:
        for name in sorted(f.files):
            a = np.ascontiguousarray(f[name])
            h.update(f"{name}{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def pipeline_hashes(out: Path) -> dict[str, str]:
    """Run the tiny pipeline into ``out`` and hash what it made."""
    os.environ[WORKERS_ENV] = "1"  # the clients in this process: no worker start-up to pay
    metrics = run_to_dir(parse_scenario(tiny_scenario()), out, retrain=True)
    data = hashlib.sha256()
    for f in sorted((out / "training" / "data").glob("*.npz")):
        data.update(f.name.encode())
        data.update(_arrays_sha256(f).encode())
    _, params, _ = load_model(out / "model.npz")
    numbers = {k: v for k, v in metrics.items() if isinstance(v, (int, float, list, dict))}
    return {"data": data.hexdigest(), "model": params_sha256(params),
            "trajectory": _arrays_sha256(out / "trajectory.npz"),
            "metrics": hashlib.sha256(json.dumps(numbers, sort_keys=True).encode()).hexdigest(),
            "golden_training": golden_hash()}


if __name__ == "__main__":
    print(json.dumps(pipeline_hashes(Path(sys.argv[1]))))
