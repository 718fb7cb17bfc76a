"""The run directory has one writer, ``testbed/contracts/rundir.py`` (docs/ARCHITECTURE.md,
"Run directory"): no role, shell, phase driver or orchestrator writes a file itself."""

import re

from tests.support import ROOT
from tests.unit.test_layers import modules

WRITES = re.compile(r"write_atomic\(|atomic_path\(|np\.savez|append_durably\(|write_text\(|write_bytes\(|\.save\(|"
                    r"save_model\(|write_private\(|open\([^)]*[\"'][wa]b?[\"']")
# the modules that write files, and what: none of them is given a run directory to write in
# but rundir (the tools write their own reports and markers, named by them)
WRITERS = {
    "fedgrid.plant.atomic_file": "the one atomic write",
    "fedgrid.plant.importers.folder": "a converted case's folder (testbed case import)",
    "fedgrid.plant.importers.fault_library": "a converted case's fault table",
    "fedgrid.agents.policy": "the model file format (save_model; rundir.write_model says where)",
    "fedgrid.agents.features": "the training data format (LocalData.save; rundir says where)",
    "fedgrid.testbed.contracts.rundir": "the run directory",
    "fedgrid.testbed.contracts.access": "credentials and secret files (0600)",
    "fedgrid.testbed.runs.model_cache": "the model cache's entries",
    "fedgrid.testbed.shells.certs": "TLS certificates",
    "fedgrid.testbed.shells.freezer": "the cgroup freezers' control files",
    # a process's stdout opened on its log (the file rundir.logs_dir names), not written to here
    "fedgrid.testbed.runs.supervisor": "a role process's log, as its stdout",
    "fedgrid.testbed.shells.forkserver": "a forked role's log, as its stdout",
}


def test_only_rundir_writes_in_a_run_directory():
    found = {}
    for path, module in modules():
        if module.startswith("fedgrid.testbed.tools") or module in WRITERS:
            continue
        if WRITES.search(path.read_text()):
            found[module] = str(path.relative_to(ROOT))
    assert not found, f"these modules write files themselves (rundir should): {found}"


def test_every_listed_writer_still_writes():
    texts = {module: path.read_text() for path, module in modules()}
    assert all(WRITES.search(texts[m]) for m in WRITERS), [m for m in WRITERS if not WRITES.search(texts[m])]
