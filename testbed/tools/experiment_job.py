"""One run of ``testbed experiment --jobs N``, as its own process.

``python -m fedgrid.testbed.tools.experiment_job RUN_DIR CACHE``: runs the resolved scenario
in ``RUN_DIR/scenario.yaml`` exactly as a serial experiment would (``experiment.run_cell``,
the model cache at ``CACHE``, shared with the other jobs under its lock) and writes its
summary row to ``RUN_DIR/job.json`` (and, when it is ok, ``run_done.json``: ``reuse.mark_done``), with ``peak_rss_mb``: the peak resident memory of the
job process or of its largest child (``up``'s processes), MiB. It dies with the experiment (``FEDGRID_PARENT_PID``)
and stops on SIGTERM or SIGINT, its own processes first (exit 130).
"""

from __future__ import annotations

import json
import resource
import signal
import sys
from pathlib import Path

from fedgrid.testbed.contracts.rundir import SCENARIO_FILE, _json_safe
from fedgrid.testbed.contracts.scenario import load_scenario
from fedgrid.testbed.shells.procutil import die_with_parent
from fedgrid.testbed.tools.experiment import run_cell
from fedgrid.testbed.tools.experiment.reuse import mark_done


def peak_rss_mb() -> float:
    """The larger of this process's peak resident set and its largest waited-for child's, MiB
    (``getrusage``: Linux reports KiB)."""
    return max(resource.getrusage(who).ru_maxrss for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)) / 1024


def main(argv=None) -> int:
    run_dir, cache = (Path(a) for a in (argv or sys.argv[1:]))
    die_with_parent()
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        scenario = load_scenario(run_dir / SCENARIO_FILE)
        row, _ = run_cell(scenario, run_dir, cache, {}, say=print, progress=False)
    except KeyboardInterrupt:
        return 130
    row["peak_rss_mb"] = peak_rss_mb()
    (run_dir / "job.json").write_text(json.dumps(_json_safe(row)) + "\n")
    if row["status"] == "ok":
        mark_done(run_dir, scenario, row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
