"""``testbed bench plant`` runs as the README says."""

from tests.support import run_cli


def test_bench_plant_runs():
    r = run_cli("bench", "plant", "--repeats", "1")
    assert r.returncode == 0, r.stderr
    assert "x real time" in r.stdout

