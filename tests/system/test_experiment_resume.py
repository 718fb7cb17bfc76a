"""`testbed experiment --out DIR` resumes: SIGKILLed in the middle, it keeps every finished
run as it was and writes the summary an uninterrupted experiment writes; a cell that is the
same run under every seed runs once."""

import hashlib
import json
import re
import signal
import subprocess

import pytest
import yaml

from tests.support import cli_exe, run_cli, small_run, wait_for

# two cells, two seeds, no random element: each cell runs once and is reported for both seeds
# (which scenarios draw from their seed: tests/unit/test_experiment_reuse.py)
EXPERIMENT = {
    "experiment": "resumed",
    "base": small_run("b", plant={"horizon": 4.0}),
    "seeds": 2,
    "variants": {"law": {"cpfl": {}, "dpfl": {"deployment": {"default": "dpfl"}}}},
    "tables": [{"title": "G6 nadir", "rows": ["nadir"], "columns": "law", "value": "generators.G6.nadir", "digits": 4}],
}
RUNS = ["resumed_cpfl_s0", "resumed_cpfl_s1", "resumed_dpfl_s0", "resumed_dpfl_s1"]


def _files(run_dir):
    """{file: (sha256, mtime_ns)} of a run directory (links followed)."""
    return {str(p.relative_to(run_dir)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(run_dir.rglob("*")) if p.is_file()}


def _timeless(out):
    """summary.md and summary.json without the wall times and the output folder's name."""
    md = (out / "summary.md").read_text().replace(str(out), "OUT")
    md = re.sub(r"\| [0-9.]+ \|\n", "| WALL |\n", md)  # the last column of the run table: wall (s)
    summary = json.loads((out / "summary.json").read_text().replace(str(out), "OUT"))
    for r in summary["rows"]:
        r.pop("wall_s")
    return md, summary


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    d = tmp_path_factory.mktemp("uninterrupted")
    f = d / "resumed.yaml"
    f.write_text(yaml.safe_dump(EXPERIMENT, sort_keys=False))
    r = run_cli("experiment", str(f), "--out", str(d / "out"), timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    return f, d / "out", r.stdout


def test_a_cell_without_a_random_element_runs_once_for_every_seed(uninterrupted):
    _, out, stdout = uninterrupted
    assert "2 runs are the same as another seed's" in stdout and stdout.count("== resumed_") == 2
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert [r["scenario"] for r in rows] == RUNS and all(r["status"] == "ok" for r in rows)
    for first, same in (rows[0:2], rows[2:4]):
        assert same["same_as"] == first["scenario"] and "same_as" not in first and same["wall_s"] is None
        assert {k: v for k, v in same.items() if k not in ("scenario", "same_as", "wall_s")} == \
            {k: v for k, v in first.items() if k not in ("scenario", "wall_s")}
    assert rows[0]["fallback_steps"] == 0 and rows[0]["worst_nadir"] != rows[2]["worst_nadir"]  # two laws, two runs
    s1 = out / "resumed_dpfl_s1"
    assert yaml.safe_load((s1 / "scenario.yaml").read_text())["seed"] == 1
    assert (s1 / "trajectory.npz").is_symlink() and (s1 / "metrics.json").read_bytes() == \
        (out / "resumed_dpfl_s0" / "metrics.json").read_bytes()
    for cell in json.loads((out / "summary.json").read_text())["tables"][0]["cells"][0]:
        assert cell["seeds"] == 2 and cell["per_seed"]["0"] == cell["per_seed"]["1"]


def test_sigkill_in_the_middle_then_resume_keeps_the_finished_runs_and_the_summary(uninterrupted, tmp_path):
    f, full, _ = uninterrupted
    out = tmp_path / "out"
    proc = subprocess.Popen([cli_exe(), "experiment", str(f), "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: (out / RUNS[0] / "run_done.json").exists() and (out / RUNS[2]).exists(), 120,
                 "the first run to finish and the second to start")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not (out / "summary.json").exists()
    finished = [n for n in RUNS if (out / n / "run_done.json").exists()]
    assert finished and len(finished) < len(RUNS)
    assert (out / RUNS[2]).exists()  # the run in flight when the experiment was killed: partial, run again
    before = {n: _files(out / n) for n in finished}
    again = run_cli("experiment", str(f), "--out", str(out), timeout=300)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr
    assert f"{len(finished)} of 4 runs finished already, kept" in again.stdout
    for n in finished:
        assert _files(out / n) == before[n], n  # the same files, not rewritten
    assert _timeless(out) == _timeless(full)


def test_a_finished_run_of_another_scenario_is_one_line_naming_it(uninterrupted, tmp_path):
    f, full, _ = uninterrupted
    changed = {**EXPERIMENT, "base": small_run("b", plant={"horizon": 4.0, "alpha": 0.6})}
    g = tmp_path / "resumed.yaml"
    g.write_text(yaml.safe_dump(changed, sort_keys=False))
    r = run_cli("experiment", str(g), "--out", str(full), timeout=120)
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 4 and all("a finished run that this experiment would not make: its scenario differs" in line
                                   for line in lines), lines
    assert str(full / RUNS[0]) in lines[0]
    assert (full / RUNS[0] / "run_done.json").exists()  # nothing removed
