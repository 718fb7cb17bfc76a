"""``testbed validate`` as a command: one line per problem, broken YAML, every shipped scenario."""

import yaml

from tests.support import SCENARIOS, run_cli
from tests.unit.test_validate import mutate


def test_cli_rejects_with_one_line_per_problem(tmp_path):
    raw = mutate(("plant", "dt"), -1)
    raw["plant"]["gamma"] = 3
    raw["deployment"]["G3"] = "magic"
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(raw))
    r = run_cli("validate", str(f))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 3, r.stderr
    assert any("plant.dt: expected" in line and "found -1" in line for line in lines)
    assert any("plant.gamma" in line for line in lines)
    assert any("deployment.G3" in line and "'magic'" in line for line in lines)
    assert all(line.startswith(str(f)) for line in lines)


def test_cli_rejects_broken_yaml_and_duplicate_keys(tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("name: x\nplant: {dt: [\n")
    r = run_cli("validate", str(f))
    assert r.returncode == 2 and "valid YAML" in r.stderr
    f.write_text("name: x\nname: y\n")
    r = run_cli("validate", str(f))
    assert r.returncode == 2 and "duplicate key" in r.stderr


def test_cli_accepts_every_shipped_scenario():
    files = sorted(str(p) for p in SCENARIOS.glob("**/*.yaml"))
    assert len(files) >= 11
    r = run_cli("validate", *files)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(": ok") == len(files)


def test_run_and_up_point_an_experiment_file_to_testbed_experiment():
    f = SCENARIOS / "experiments" / "table4.yaml"
    for command in ("run", "up"):
        r = run_cli(command, str(f))
        assert r.returncode == 2 and r.stderr.strip().splitlines() == [
            f"{f}: an experiment file (a set of scenarios): run it with testbed experiment {f}"], r.stderr

