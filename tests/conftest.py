import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from plant.model import GridModel

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def model() -> GridModel:
    return GridModel.ieee39()


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run the installed ``testbed`` console script (as a user would)."""
    exe = shutil.which("testbed") or str(Path(sys.executable).parent / "testbed")
    return subprocess.run([exe, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout)
