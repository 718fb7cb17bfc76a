"""What a role process loads: ``python -m fedgrid.testbed.shells.node`` imports the node
shell, loads its scenario and builds its role (``phase_roles.build_role``); a fresh
interpreter does the same for every role of a small training's phases, and none of the
heavy packages (``test_layers.HEAVY``: networkx, torch, zenoh, ...) is in its
``sys.modules``. Zenoh comes with the bus session, cryptography with TLS, networkx with a
strategy's hop tables: each is imported by the function that needs it."""

import json
import subprocess
import sys

from tests.support import ROOT, short_training, write_scenario
from tests.unit.test_layers import HEAVY

BUILD_EVERY_ROLE = """
import json, sys
from pathlib import Path

import fedgrid.testbed.shells.node  # noqa: F401  what `python -m fedgrid.testbed.shells.node` imports
import numpy as np
from fedgrid.agents.features import LocalData
from fedgrid.testbed.contracts.scenario import grid_model, load_scenario
from fedgrid.testbed.shells.phase_roles import build_role, phase_roles, phases

scenario = load_scenario(sys.argv[1])
model = grid_model(scenario)
data = {g: LocalData(*(np.linspace(0.0, 1.0, 64) for _ in LocalData.FIELDS)) for g in scenario.agents}
built = [[str(phase), name, type(build_role(name, scenario, model, phase=phase, workdir=Path(sys.argv[2]), data=data)).__name__]
         for phase in phases(scenario) for name in phase_roles(phase, scenario)]
print(json.dumps({"built": built, "modules": sorted(sys.modules)}))
"""


def test_a_role_process_loads_no_heavy_package(tmp_path):
    scenario = write_scenario(tmp_path / "s.yaml", short_training())
    r = subprocess.run([sys.executable, "-c", BUILD_EVERY_ROLE, str(scenario), str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.splitlines()[-1])
    built = {(phase, name) for phase, name, _ in got["built"]}
    assert {p for p, _ in built} == {"collect", "train", "execute"}
    assert {("train", "aggregator"), ("train", "agent/G2"), ("execute", "plant"), ("execute", "agent/G10")} <= built
    loaded = {m.split(".")[0] for m in got["modules"]}
    assert "fedgrid" in loaded and "numba" in loaded  # the physics and the training kernel
    assert not loaded & HEAVY, f"a role process imports {sorted(loaded & HEAVY)} (see test_layers.py)"
