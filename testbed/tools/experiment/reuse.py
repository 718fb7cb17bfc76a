"""What an experiment need not run again: the runs an interrupted experiment finished, and
the cells that are the same run under another seed.

**Finished runs.** Every run that ends ``ok`` leaves ``RUN_DIR/run_done.json`` (``mark_done``,
written atomically and last, after its report): its summary row, the sha256 of its resolved
scenario (``scenario_digest``: every setting, the seed included), the sha256 of its case's
data files and the fingerprint of the code that makes a run (``code_fingerprint.RUN_ROOTS``).
``testbed experiment FILE --out DIR`` on a directory that holds an earlier run of the same
experiment (``plan``) keeps every run whose marker matches all three, removes and redoes the
others (partial: interrupted, killed, failed), and so writes the summary an uninterrupted
experiment would. A marker of another scenario, case data or code is a ``ResumeMismatch``:
one line per run, naming it and what differs; nothing is removed.

**The same run.** A scenario that draws nothing from its seed (``seed_free``: no training, no
link fault whose fate is drawn (``netem.DRAWN_KINDS``), no adversary, no process outage,
which needs real processes and wall time) gives the same run under every seed, so the cells
that differ only by their seed (``same_key``) run once: the first in the experiment's order,
and every other is reported with that run's row and metrics (``row["same_as"]``), its run
directory holding its own ``scenario.yaml`` and links to the first one's files
(``link_same``).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from fedgrid.plant.atomic_file import atomic_path
from fedgrid.plant.network import case_files
from fedgrid.testbed.contracts.netem import DRAWN_KINDS
from fedgrid.testbed.contracts.rundir import SCENARIO_FILE, _json_restore, _json_safe, write_scenario
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.runs.code_fingerprint import RUN_ROOTS, code_modules, fingerprint

DONE_FILE = "run_done.json"  # RUN_DIR/: the run finished ok (its row, what it was made from)


class ResumeMismatch(Exception):
    """Finished runs in the output directory that another scenario, case or code made: one
    line per run."""


def _sha(value) -> str:
    return hashlib.sha256(json.dumps(_json_safe(value), sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def scenario_digest(sc: Scenario) -> str:
    """sha256 of the resolved scenario (``Scenario.to_dict``: every default filled in, the
    seed included)."""
    return _sha(sc.to_dict())


def _data(sc: Scenario) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in case_files(sc.case)}


def _made_of(sc: Scenario) -> dict:
    return {"scenario_sha256": scenario_digest(sc), "data": _data(sc), "code": fingerprint(code_modules(RUN_ROOTS))}


def mark_done(run_dir: Path, sc: Scenario, row: dict) -> None:
    """Record that ``run_dir`` holds the finished run of ``sc`` with summary row ``row``."""
    with atomic_path(Path(run_dir) / DONE_FILE, durable=True) as tmp:
        tmp.write_text(json.dumps(_json_safe({"row": row, **_made_of(sc)}), indent=1, sort_keys=True) + "\n")


def read_done(run_dir: Path) -> dict | None:
    """The marker of a finished run (row restored: ``"inf"`` back to infinity), or None."""
    try:
        done = json.loads((Path(run_dir) / DONE_FILE).read_text())
    except (OSError, ValueError):
        return None
    return _json_restore(done) if isinstance(done, dict) and isinstance(done.get("row"), dict) else None


def _difference(done: dict, sc: Scenario) -> str | None:
    """What differs between a finished run's marker and ``sc`` now, or None."""
    now = _made_of(sc)
    if done.get("scenario_sha256") != now["scenario_sha256"]:
        return "its scenario differs (scenario.yaml there against the experiment's cell)"
    if done.get("data") != now["data"]:
        return f"the case's data files ({sc.case}) changed"
    if done.get("code") != now["code"]:
        return f"other code made it (code {done.get('code')}, this fedgrid's {now['code']})"
    return None


@dataclass
class Plan:
    """What to do with each scenario of an experiment in its output directory: ``kept``
    {name: row} (finished, nothing to run), ``same_as`` {name: the name of the run it is the
    same as}, and ``run`` (the scenarios to run, in the experiment's order)."""

    kept: dict[str, dict]
    same_as: dict[str, str]
    run: list[Scenario]


def seed_free(sc: Scenario) -> bool:
    """Whether ``sc`` gives the same run under every seed (see the module docstring)."""
    return (sc.training is None and not sc.outages and not sc.adversaries
            and all(f.kind not in DRAWN_KINDS for f in sc.network))


def same_key(sc: Scenario) -> str | None:
    """The key two seed-free cells share when they are the same run (their resolved
    scenarios but for name, description and seed), None for a scenario with a random element."""
    if not seed_free(sc):
        return None
    return _sha({k: v for k, v in sc.to_dict().items() if k not in ("name", "description", "seed")})


def plan(out: Path, scenarios: list[Scenario]) -> Plan:
    """Which runs of ``scenarios`` in ``out`` are finished and kept, which are the same as
    another, and which run; removes the partial run directories (they run again). Raises
    ``ResumeMismatch`` (before removing anything) when a finished run was made otherwise."""
    first: dict[str, str] = {}
    same_as: dict[str, str] = {}
    for sc in scenarios:
        key = same_key(sc)
        if key is not None and key in first:
            same_as[sc.name] = first[key]
        elif key is not None:
            first[key] = sc.name
    kept: dict[str, dict] = {}
    problems: list[str] = []
    for sc in scenarios:
        done = read_done(Path(out) / sc.name)
        if done is None:
            continue
        why = _difference(done, sc)
        if why is None:
            kept[sc.name] = done["row"]
        else:
            problems.append(f"{Path(out) / sc.name}: a finished run that this experiment would not make: {why}; remove it "
                            "or choose another --out")
    if problems:
        raise ResumeMismatch("\n".join(problems))
    for sc in scenarios:
        d = Path(out) / sc.name
        if sc.name not in kept and (d.exists() or d.is_symlink()):
            shutil.rmtree(d) if d.is_dir() and not d.is_symlink() else d.unlink()
    run = [sc for sc in scenarios if sc.name not in kept and sc.name not in same_as]
    return Plan(kept, same_as, run)


def link_same(out: Path, sc: Scenario, first: str, row: dict) -> dict:
    """The run directory of ``sc``, the same run as ``first``'s: its own ``scenario.yaml``,
    relative links to every other file of ``first``'s, and its row (``first``'s, under its
    own name, ``same_as`` set, no wall time of its own); marked done."""
    d = Path(out) / sc.name
    d.mkdir(parents=True, exist_ok=True)
    for f in sorted((Path(out) / first).iterdir()):
        if f.name not in (SCENARIO_FILE, DONE_FILE):
            os.symlink(Path("..") / first / f.name, d / f.name)
    write_scenario(d, sc.to_dict())
    same = {**row, "scenario": sc.name, "same_as": first, "wall_s": None}
    same.pop("peak_rss_mb", None)
    mark_done(d, sc, same)
    return same
