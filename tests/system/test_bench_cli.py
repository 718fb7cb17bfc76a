"""``testbed bench plant``, ``sweep``, ``train``, ``scale`` and ``flood`` run as the README says."""

import re

from tests.support import run_cli


def test_bench_plant_times_the_loop_the_roles_and_the_command_in_one_run():
    from fedgrid.testbed.tools.bench_plant import bench_plant, results_text

    text = results_text(bench_plant(repeats=1, horizon=30.0))  # the command's 300 s: 10x the same work
    assert "x real time" in text
    roles = re.search(r"through the roles in one process: ([\d.]+) s = ([\d.]+)x the plant loop", text)
    command = re.search(r"testbed run command .*: ([\d.]+) s = ([\d.]+)x the plant loop", text)
    assert roles and command, text
    # figures, not a race: on a loaded machine a later arm can take less time than an earlier one
    assert all(float(m.group(i)) > 0 for m in (roles, command) for i in (1, 2))


def test_bench_sweep_times_both_arms_of_a_small_experiment(tmp_path):
    import yaml

    (tmp_path / "base.yaml").write_text(yaml.safe_dump({"name": "b", "plant": {"horizon": 4.0}, "grid": {"fault": "F2"}}))
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump({
        "experiment": "tiny", "base": "base.yaml",
        "variants": {"controller": {"CPFL": {"deployment": {"default": "cpfl"}}, "DPFL": {"deployment": {"default": "dpfl"}}}},
        "tables": [{"rows": ["avg"], "columns": "controller", "value": "average_stability_time_s"}]}))
    r = run_cli("bench", "sweep", "--experiment", str(tmp_path / "tiny.yaml"), "--seeds", "1", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "seeds: 1 (2 runs, cold model cache each)" in r.stdout
    m = re.search(r"--jobs 1: ([\d.]+) s; --jobs 2: ([\d.]+) s; speed-up ([\d.]+)x", r.stdout)
    assert m and float(m.group(3)) > 0, r.stdout
    peak = re.search(r"peak memory per run .*: median (\d+) MiB, max (\d+) MiB", r.stdout)
    assert peak and 30 < int(peak.group(1)) <= int(peak.group(2)) < 4000, r.stdout
    r = run_cli("bench", "sweep", "--seeds", "0")
    assert r.returncode == 2 and r.stderr.startswith("--seeds")
    (tmp_path / "broken.yaml").write_text(yaml.safe_dump({"experiment": "broken", "base": "missing.yaml"}))
    r = run_cli("bench", "sweep", "--experiment", str(tmp_path / "broken.yaml"), timeout=300)
    assert r.returncode == 1 and r.stderr.startswith("bench sweep: testbed experiment --jobs 1 exited 2: "), r.stderr
    assert "missing.yaml" in r.stderr and "Traceback" not in r.stderr


def test_bench_train_times_both_arms_and_finds_the_same_model(tmp_path):
    from tests.support import write_scenario
    from tests.system.test_pipeline import SMALL

    f = write_scenario(tmp_path / "small.yaml", SMALL)
    r = run_cli("bench", "train", "--scenario", str(f), "--workers", "2", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    arms = re.findall(r"collect ([\d.]+) s, train ([\d.]+) s, execute ([\d.]+) s, whole ([\d.]+) s", r.stdout)
    assert len(arms) == 2 and "clients on 2 processes" in r.stdout, r.stdout
    assert all(float(whole) > float(train) > 0 for _, train, _, whole in arms)
    assert re.search(r"speed-up: train [\d.]+x, whole pipeline [\d.]+x; same model bit for bit: yes", r.stdout)
    r = run_cli("bench", "train", "--scenario", str(write_scenario(tmp_path / "plain.yaml", {"name": "p"})))
    assert r.returncode == 2 and r.stderr.startswith("bench train: ") and "no training section" in r.stderr


def test_bench_scale_measures_each_case_it_is_given():
    r = run_cli("bench", "scale", "--cases", "kundur,ieee14", "--steps", "100", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = {m.group(1): m for m in re.finditer(r"^\| (\w+) \| (\d+) \| (\d+) \| ([\d.]+) \| (\d+) \| ([\d.]+) \| (\d+) \| "
                                               r"(\d+) \| (\d+) \| (\d+) \|$", r.stdout, re.M)}
    assert set(rows) == {"kundur", "ieee14"}, r.stdout
    assert rows["kundur"].group(2, 3) == ("3", "8") and rows["ieee14"].group(2, 3) == ("4", "9")  # + plant, center, aggregator, router, fork server
    for m in rows.values():  # about three messages per agent and step (pmu, cmd, act), memory measured
        assert 2.5 * int(m.group(2)) <= int(m.group(7)) <= 6 * int(m.group(2)) + 10, m.group(0)
        assert int(m.group(8)) > 50 and int(m.group(9)) > 20 and float(m.group(5)) > 0
    r = run_cli("bench", "scale", "--cases", "nowhere")
    assert r.returncode == 2 and r.stderr.startswith("--cases: shipped cases")
    r = run_cli("bench", "scale", "--steps", "50")
    assert r.returncode == 2 and r.stderr.startswith("--steps: expected 100 or more")


def test_bench_flood_measures_both_arms_and_the_caps_hold():
    from fedgrid.testbed.contracts.protocol import STEP_HZ
    from fedgrid.testbed.tools.bench_flood import bench_flood, results_text

    r = bench_flood(seconds=1.0, repeats=1)
    (without,), (with_caps,) = r["arms"]["without caps"], r["arms"]["with caps"]
    assert with_caps["round_trips"] > 0 and with_caps["lost"] == 0
    # the router dropped part of the flood (both rates are over the same seconds: fewer reached than were sent),
    # and what reached the plant kept to the cap; how fast this machine floods is the bench's to say
    assert 0 < with_caps["reached_per_s"] < with_caps["flood_per_s"] and with_caps["reached_per_s"] <= 1.5 * STEP_HZ
    assert without["flood_per_s"] > 0 and r["max_ratio"] is not None
    assert "without caps / with" in results_text(r)


def test_sigterm_stops_a_bench_and_every_process_it_started():
    """SIGTERM is Ctrl-C for a bench: the transport bench's router and responders go with it."""
    import os
    import signal
    import subprocess

    from tests.support import cli_exe, session_members, wait_for

    proc = subprocess.Popen([cli_exe(), "bench", "transport", "--steps", "100000", "--repeats", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_for(lambda: len(session_members(proc.pid)) >= 5, 60, "the bench's router and responders")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 130
        wait_for(lambda: not session_members(proc.pid), 10, "every process of the bench to end")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in session_members(proc.pid):  # a failed stop: its leftovers, by their PIDs
            os.kill(pid, signal.SIGKILL)
