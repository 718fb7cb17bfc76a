"""A user's control law named ``module:Class`` (tests/support/fixture_law.py): seen by
``testbed validate``, the same run under ``testbed run``, ``testbed up`` and the reference
loop, its code in the trajectory, its name in the metrics and the report, its row in the
laws' table."""

import numpy as np

from fedgrid.plant import laws
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.rundir import read_run_dir
from fedgrid.testbed.contracts.scenario import parse_scenario
from tests.support import ROOT, run_cli, shipped, write_scenario

DROOP, CENTRAL = "tests.support.fixture_law:Droop", "tests.support.fixture_law:CentralDroop"
K_ACT = 75  # F2 clears at 0.75 s


def scenario(**deployment) -> dict:
    raw = shipped("f2_cpfl")
    raw["plant"] = {**raw.get("plant", {}), "horizon": 6.0}
    raw["deployment"] = deployment
    return raw


def test_a_users_law_runs_the_same_under_run_up_and_the_reference_loop(tmp_path, model):
    raw = scenario(default=DROOP, G1=CENTRAL, G5=CENTRAL, G6="cpfl")
    f = write_scenario(tmp_path / "droop.yaml", raw | {"name": "droop"})
    assert run_cli("validate", str(f), cwd=ROOT).returncode == 0
    r = run_cli("run", str(f), "--out", str(tmp_path / "run"), cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    u = run_cli("up", str(f), "--out", str(tmp_path / "up"), cwd=ROOT, timeout=600)
    assert u.returncode == 0, u.stdout[-2000:] + u.stderr
    run, up = read_run_dir(tmp_path / "run"), read_run_dir(tmp_path / "up")
    for key in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(run.trajectory[key], up.trajectory[key]), key
    ref = run_scenario(parse_scenario(raw | {"name": "droop"}), model).trajectory
    for key in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(run.trajectory[key], getattr(ref, key)), key
    src = run.trajectory["source"][K_ACT:]
    assert set(src[:, 0]) == {9} and set(src[:, 4]) == {9} and set(src[:, 5]) == {2}  # G1, G5 central; G6 cpfl
    assert set(np.delete(src, [0, 4, 5], axis=1).ravel()) == {8}  # the others droop, from their own PMU
    # the droop law's set-point, by hand: -alpha omega (no washout: omega_ref = 0)
    k = K_ACT + 40
    assert run.trajectory["p_u"][k, 2] == -0.5 * run.trajectory["omega"][k, 2]
    steps = run.metrics["communication"]["fallbacks"]
    assert all(n == 0 for n in steps.values())  # every step under its deployed law (by name, not module:Class)
    control = run.metrics["control_steps"]
    assert control["G3"] == {"droop": 601 - K_ACT} and control["G1"] == {"central_droop": 601 - K_ACT}
    report = (tmp_path / "run" / "report.md").read_text()
    assert f"| droop {601 - K_ACT} |" in report and f"| central_droop {601 - K_ACT} |" in report  # steps by source
    assert "droop" in laws.LAWS  # registered here too, by the parse above
    rows = laws.table()
    assert "| `droop` | 8 | agent | no | yes | yes | frequency droop P_u = -alpha omega, from the generator's own PMU |" in rows


def test_a_users_law_with_another_laws_code_is_refused_in_one_line(tmp_path):
    f = write_scenario(tmp_path / "bad.yaml", scenario(default="tests.support.fixture_law:TakesCpflsCode") | {"name": "bad"})
    r = run_cli("validate", str(f), cwd=ROOT)
    assert r.returncode == 2
    assert "deployment.default: expected a law with a code in 8..127" in r.stdout + r.stderr
