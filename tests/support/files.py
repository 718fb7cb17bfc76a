"""Reading what a run wrote, for assertions."""

import struct
from pathlib import Path

import numpy as np

from fedgrid.testbed.runs.orchestrator import up
from fedgrid.testbed.runs.pipeline import run_to_dir


def png_size(path):
    """(width, height) of a PNG file, after checking its signature."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def run_and_up(scenario, tmp: Path, retrain: bool = False) -> None:
    """``scenario`` under ``testbed run`` (``tmp/run``) and ``testbed up`` (``tmp/up``), each
    with its own model cache: both finish, with the same trajectory bit for bit (``delta``,
    ``omega``, ``p_u``, ``source``)."""
    run_to_dir(scenario, tmp / "run", retrain=retrain, cache=tmp / "cache_run")
    result = up(scenario, tmp / "up", retrain=retrain, cache=tmp / "cache_up")
    assert result.code == 0, result.reason
    with np.load(tmp / "run" / "trajectory.npz") as a, np.load(tmp / "up" / "trajectory.npz") as b:
        for key in ("delta", "omega", "p_u", "source"):
            assert np.array_equal(a[key], b[key]), key
