"""A user's attack named ``module:Class`` (tests/support/fixture_attack.py): seen by ``testbed
validate`` (its parameters under ``params``, checked), the same run under ``testbed run`` and
``testbed up``, carried out by the compromised agent, in the metrics and the report."""

import numpy as np

from fedgrid.agents import attacks
from fedgrid.testbed.contracts.rundir import read_run_dir
from tests.support import ROOT, run_cli, shipped, write_scenario

SHRINK = "tests.support.fixture_attack:Shrink"


def scenario(name: str, **adversary) -> dict:
    raw = shipped("f2_cpfl") | {"name": name}
    raw["plant"] = {**raw.get("plant", {}), "horizon": 5.0}
    if adversary:
        raw["adversaries"] = [{"gen": "G5", "attack": SHRINK, "window": [1.0, 3.0], **adversary}]
    return raw


def test_a_users_attack_is_carried_out_alike_under_run_and_up(tmp_path):
    f = write_scenario(tmp_path / "shrink.yaml", scenario("shrink", params={"gain": 0.25}))
    clean = write_scenario(tmp_path / "clean.yaml", scenario("clean"))
    assert run_cli("validate", str(f), cwd=ROOT).returncode == 0
    for name, path in (("run", f), ("clean", clean)):
        r = run_cli("run", str(path), "--out", str(tmp_path / name), cwd=ROOT, timeout=600)
        assert r.returncode == 0, r.stderr
    u = run_cli("up", str(f), "--out", str(tmp_path / "up"), cwd=ROOT, timeout=600)
    assert u.returncode == 0, u.stdout[-2000:] + u.stderr
    run, up, honest = (read_run_dir(tmp_path / n) for n in ("run", "up", "clean"))
    for key in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(run.trajectory[key], up.trajectory[key]), key
    k0 = 100  # t = 1.0 s: the first attacked step, the state still the clean run's
    assert np.array_equal(run.trajectory["delta"][k0], honest.trajectory["delta"][k0])
    assert run.trajectory["p_u"][k0, 4] == 0.25 * honest.trajectory["p_u"][k0, 4]
    assert np.array_equal(run.trajectory["p_u"][:k0], honest.trajectory["p_u"][:k0])
    assert run.metrics["adversaries"]["attacks"] == [f"{SHRINK} by G5 for 1 <= t < 3 s (gain = 0.25)"]
    assert set(run.metrics["adversaries"]["attacked"]) == {"G5"}
    assert up.metrics["adversaries"] == run.metrics["adversaries"]
    assert "shrink" in attacks.REGISTRY or attacks.resolve(SHRINK).name == "shrink"
    assert "G5" in (tmp_path / "run" / "report.md").read_text()


def test_a_users_attack_refuses_a_parameter_it_does_not_take(tmp_path):
    f = write_scenario(tmp_path / "bad.yaml", scenario("bad", params={"gian": 0.25}))
    r = run_cli("validate", str(f), cwd=ROOT)
    assert r.returncode == 2
    assert "adversaries[0].params.gian: expected nothing (tests.support.fixture_attack:Shrink takes gain)" in r.stdout + r.stderr
    f = write_scenario(tmp_path / "top.yaml", scenario("top", value=0.25))
    r = run_cli("validate", str(f), cwd=ROOT)
    assert r.returncode == 2 and "adversaries[0].value: expected nothing" in r.stdout + r.stderr
