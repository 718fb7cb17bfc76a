"""`testbed experiment`: a directory of scenarios run one after another, one summary table."""

import json

from tests.support import ROOT, run_cli, small_run, write_scenario


def test_an_experiment_directory_gives_one_row_per_scenario(tmp_path):
    d = tmp_path / "set"
    d.mkdir()
    write_scenario(d / "a_links.yaml", small_run("a_links", network=[{"kind": "link_down", "link": "G6<->center",
                                                                  "window": [1.0, 3.0]}]))
    write_scenario(d / "b_center.yaml", small_run("b_center", outages=[{"process": "center", "action": "kill", "at": 1.0}]))
    r = run_cli("experiment", str(d), "--out", str(tmp_path / "out"), timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    rows = json.loads((tmp_path / "out" / "summary.json").read_text())["rows"]
    assert [(row["scenario"], row["engine"], row["status"]) for row in rows] == [("a_links", "run", "ok"),
                                                                             ("b_center", "up", "ok")]
    a, b = rows
    assert a["messages_dropped"] == 400 and a["fell_back"] == "G6" and a["fallback_steps"] == 200
    assert a["outages"] == 0 and a["rounds"] is None
    assert b["outages"] == 1 and b["fallback_steps"] > 9 * 400  # every agent on DPFL after 1 s, to the end
    md = (tmp_path / "out" / "summary.md").read_text()
    assert "| a_links | run |" in md and "| b_center | up |" in md
    assert (tmp_path / "out" / "a_links" / "metrics.json").exists() and (tmp_path / "out" / "b_center" / "metrics.json").exists()


def test_a_bad_file_in_the_set_stops_it_before_anything_runs(tmp_path):
    d = tmp_path / "set"
    d.mkdir()
    write_scenario(d / "good.yaml", small_run("good"))
    write_scenario(d / "bad.yaml", small_run("bad", outages=[{"process": "plant", "action": "kill", "at": 1.0}]))
    r = run_cli("experiment", str(d), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "outages[0].process" in r.stderr
    assert not (tmp_path / "out").exists()


def test_table4_experiment_reproduces_the_paper_exactly(tmp_path):
    from tests.support import SCENARIOS

    r = run_cli("experiment", str(SCENARIOS / "experiments" / "table4.yaml"), "--out", str(tmp_path / "t4"), timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    tables = json.loads((tmp_path / "t4" / "summary.json").read_text())["tables"]
    hops, zones = tables
    assert hops["columns"] == ["F1", "F2", "F3", "F4", "F5"] and len(hops["rows"]) == 9
    assert all(c["here"] == c["paper"] for line in hops["cells"] for c in line)  # all 45 hop counts
    assert all(round(c["here"], 1) == c["paper"] for line in zones["cells"] for c in line)  # the 15 zone weights
    md = (tmp_path / "t4" / "summary.md").read_text()
    assert "| G6 | 4 / 4 | 8 / 8 | 1 / 1 | 7 / 7 | 7 / 7 |" in md and "| W_far | 23.4 / 23.4 |" in md
    # every figure of the summary (each run's stability times, nadirs, hops and zones) as the
    # reference has it: a change of the code that moves one fails here (wall times, the file's
    # path and the provenance aside; to 12 significant digits: the plant's arithmetic is the same
    # on every x86-64 CPU, the zones' sums of weights are numpy's, whose order may differ by one ulp)
    summary = json.loads((tmp_path / "t4" / "summary.json").read_text())
    reference = json.loads((ROOT / "tests" / "support" / "table4_summary.json").read_text())
    assert _without_timings(summary) == _without_timings(reference)


def _without_timings(doc):
    if isinstance(doc, dict):
        return {k: _without_timings(v) for k, v in doc.items() if k not in ("wall_s", "provenance", "target")}
    if isinstance(doc, list):
        return [_without_timings(v) for v in doc]
    return float(f"{doc:.12g}") if isinstance(doc, float) else doc


def test_every_shipped_experiment_expands_to_valid_scenarios():
    from fedgrid.testbed.tools.experiment import load_experiment
    from tests.support import SCENARIOS

    sizes = {f.stem: len(load_experiment(f).cells) for f in sorted((SCENARIOS / "experiments").glob("*.yaml"))}
    assert sizes == {"ess": 10, "resilience": 15, "strategies": 36, "table3": 48, "table4": 5, "table5": 15,
                     "table5_activation0": 5, "open_problem": 280, "byzantine": 300, "fdi": 48, "cases": 45,
                     "teachers": 60}
    resilience = load_experiment(SCENARIOS / "experiments" / "resilience.yaml")
    engines = {labels["scenario"]: "up" if sc.outages else "run" for labels, sc in resilience.cells}
    assert engines == {"a": "run", "b": "up", "c": "run", "d": "up", "e": "up"}
    assert [sc.seed for labels, sc in resilience.cells if labels["scenario"] == "c"] == [0, 1, 2]


def test_a_bad_experiment_file_names_its_problem(tmp_path):
    f = write_scenario(tmp_path / "e.yaml", {"experiment": "x", "base": small_run("b"),
                                             "variants": {"fault": {"F2": {"grid": {"fault": "F9"}}}},
                                             "tables": [{"rows": "fault", "columns": "nothing", "value": "x"}]})
    r = run_cli("experiment", str(f), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "grid.fault.name" in r.stderr
    assert not (tmp_path / "out").exists()


def test_an_experiment_whose_base_file_is_missing_says_so_in_one_line(tmp_path):
    f = write_scenario(tmp_path / "e.yaml", {"experiment": "x", "base": "../nowhere.yaml",
                                             "variants": {"fault": {"F2": {"grid": {"fault": "F2"}}}}})
    r = run_cli("experiment", str(f), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "base" in r.stderr and "nowhere.yaml" in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "out").exists()


def test_ctrl_c_stops_the_experiment_its_processes_and_keeps_what_finished(tmp_path):
    import signal
    import subprocess

    from tests.support import cli_exe, pid_alive, stop_with_sigint, wait_for

    d = tmp_path / "set"
    d.mkdir()
    write_scenario(d / "a_quick.yaml", small_run("a_quick"))
    long = {"plant": {"horizon": 300.0}, "outages": [{"process": "center", "action": "kill", "at": 200.0}]}
    write_scenario(d / "b_long.yaml", small_run("b_long", **long))
    write_scenario(d / "c_never.yaml", small_run("c_never", **long))
    out = tmp_path / "out"
    proc = subprocess.Popen([cli_exe(), "experiment", str(d), "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        log = out / "b_long" / "logs" / "plant.log"
        wait_for(lambda: log.exists() and "started stepping" in log.read_text(), 90, "b_long to step")
        info = json.loads((out / "b_long" / "processes.json").read_text())
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        stop_with_sigint(proc)
    assert proc.returncode == 130, stdout[-2000:] + stderr
    assert "interrupted: 1 of 3 scenarios finished" in stdout
    assert not [name for name, pid in info["pids"].items() if pid_alive(pid)]
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert [(r["scenario"], r["status"]) for r in rows] == [("a_quick", "ok"), ("b_long", "interrupted")]
    assert not (out / "c_never").exists()


def test_without_out_an_experiment_shares_the_model_cache_of_testbed_run(tmp_path):
    """A model `testbed run` trained is not trained again by an experiment (and the other way
    round): without --out both use logs/cache."""
    raw = small_run("shared", plant={"horizon": 5.0}, deployment={"default": "nn"},
                training={"horizon": 20.0, "hidden": [4], "epochs": 1, "batch_size": 128},
                federation={"rounds": 2})
    f = write_scenario(tmp_path / "shared.yaml", raw)
    first = run_cli("run", str(f), cwd=tmp_path, timeout=300)
    assert first.returncode == 0 and "train: 2 rounds" in first.stdout, first.stdout[-2000:] + first.stderr
    again = run_cli("experiment", str(f), cwd=tmp_path, timeout=300)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr
    assert "global model from the cache" in again.stdout and "train:" not in again.stdout
    assert len(list((tmp_path / "logs" / "cache" / "models").iterdir())) == 1  # one model, trained once


def test_an_experiment_with_seeds_reports_intervals_and_paired_differences(tmp_path):
    import yaml

    raw = {"experiment": "seeded", "base": small_run("b", network=[{"kind": "loss", "link": "G6<->center",
                                                               "p": 0.3, "window": [1.0, 5.0]}]),
           "seeds": 2,
           "variants": {"controller": {"CPFL": {}, "DPFL": {"deployment": {"default": "dpfl"}}}},
           "tables": [{"title": "worst nadir", "rows": ["nadir"], "columns": "controller", "value": "generators.G6.nadir",
                       "digits": 3}],
           "comparisons": [{"axis": "controller", "a": "CPFL", "b": "DPFL", "value": "generators.G6.nadir", "digits": 3}]}
    f = tmp_path / "seeded.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    r = run_cli("experiment", str(f), "--out", str(tmp_path / "out"), timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["seeds"] == [0, 1] and summary["provenance"]["fedgrid"]["commit"]
    assert [row["scenario"] for row in summary["rows"]] == ["seeded_CPFL_s0", "seeded_CPFL_s1", "seeded_DPFL_s0",
                                                            "seeded_DPFL_s1"]
    cell = summary["tables"][0]["cells"][0][0]
    assert set(cell["per_seed"]) == {"0", "1"} and cell["seeds"] == 2 and cell["ci95"] is not None
    [comp] = summary["comparisons"]
    assert comp["rows"][0]["pairs"] == 2
    md = (tmp_path / "out" / "summary.md").read_text()
    assert "Seeds: 0, 1 (2 per cell)." in md and "CPFL - DPFL (mean ± 95 % CI)" in md


def test_jobs_2_runs_two_at_once_and_gives_the_serial_results(tmp_path):
    from tests.support import assert_same_results, write_mixed_set

    d = write_mixed_set(tmp_path / "set")
    serial = run_cli("experiment", str(d), "--out", str(tmp_path / "serial"), timeout=600)
    parallel = run_cli("experiment", str(d), "--out", str(tmp_path / "parallel"), "--jobs", "2", timeout=600)
    assert serial.returncode == 0 and parallel.returncode == 0, parallel.stdout[-3000:] + parallel.stderr
    assert "2 running" in parallel.stdout
    assert_same_results(tmp_path / "serial", tmp_path / "parallel")  # in-process runs: bit for bit


def test_ctrl_c_stops_every_job_of_a_parallel_sweep_and_keeps_the_summary(tmp_path):
    import signal
    import subprocess

    from tests.support import (
        assert_group_gone,
        cli_exe,
        pid_alive,
        processes,
        stopped_at_exit,
        wait_for,
        write_long_set,
    )

    d = write_long_set(tmp_path / "set")
    out = tmp_path / "out"
    proc = subprocess.Popen([cli_exe(), "experiment", str(d), "--out", str(out), "--jobs", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with stopped_at_exit(proc):
        wait_for(lambda: all((out / n / "processes.json").exists() for n in ("long1", "long2")), 240, "two runs")
        infos = [wait_for(lambda n=n: processes(out / n)["pids"].get("plant") and processes(out / n), 60, n)
                 for n in ("long1", "long2")]
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    for info in infos:
        assert_group_gone(info)
        assert not pid_alive(info["orchestrator"])  # the job process itself
    assert not (out / "long3").exists()  # never started
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert [(r["scenario"], r["status"]) for r in rows] == [("long1", "interrupted"), ("long2", "interrupted")]


def test_two_parallel_runs_that_need_one_model_train_it_once(tmp_path):
    """The model cache's lock: the second job waits for the first's training, then finds it."""
    fl = {"plant": {"horizon": 5.0}, "grid": {"fault": "F2"}, "seed": 1,
          "training": {"horizon": 10.0, "hidden": [8], "epochs": 2, "batch_size": 64}, "federation": {"rounds": 2}}
    d = tmp_path / "set"
    d.mkdir()
    write_scenario(d / "nn_all.yaml", {**fl, "name": "nn_all", "deployment": {"default": "nn"}})
    write_scenario(d / "nn_half.yaml", {**fl, "name": "nn_half", "deployment": {"default": "nn", "G2": "dpfl"}})
    r = run_cli("experiment", str(d), "--out", str(tmp_path / "out"), "--jobs", "2", timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    sources = []
    for name in ("nn_all", "nn_half"):
        events = [json.loads(line) for line in (tmp_path / "out" / name / "events.jsonl").read_text().splitlines()]
        sources += [e["what"] for e in events if e["kind"] == "model"]
    assert sorted(s.split(" (")[0] for s in sources) == ["global model from the cache", "global model trained in this run"]
    assert len(list((tmp_path / "out" / "cache" / "models").glob("*/model.npz"))) == 1
