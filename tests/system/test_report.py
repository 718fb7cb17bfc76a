"""`testbed report`: report.md and non-empty figures of the expected size for a finished run."""


from fedgrid.testbed.tools.report import FIGURE_PX
from tests.support import png_size, run_cli, write_scenario


def test_run_writes_a_report_with_figures_of_the_expected_size(tmp_path):
    raw = {"name": "rep", "plant": {"horizon": 8.0}, "grid": {"fault": "F2"},
           "network": [{"kind": "link_down", "link": "G6<->center", "window": [1.0, 3.0]}]}
    f = write_scenario(tmp_path / "rep.yaml", raw)
    r = run_cli("run", str(f), "--out", str(tmp_path / "run"))
    assert r.returncode == 0, r.stderr
    assert f"report: {tmp_path / 'run' / 'report.md'}" in r.stdout
    figs = tmp_path / "run" / "figures"
    for name in ("omega", "delta", "p_u", "sources"):
        png = figs / f"{name}.png"
        assert png.stat().st_size > 10_000, name  # drawn, not blank
        assert png_size(png) == FIGURE_PX, name
    md = (tmp_path / "run" / "report.md").read_text()
    assert "# rep" in md and "| G10 |" in md and "![omega](figures/omega.png)" in md
    assert "| G6->center | pmu | 801 | 601 | 0 | 200 | 0 |" in md  # the link ledger
    # again from the command, on the finished directory
    (tmp_path / "run" / "report.md").unlink()
    r = run_cli("report", str(tmp_path / "run"))
    assert r.returncode == 0 and (tmp_path / "run" / "report.md").exists()
    assert run_cli("report", str(tmp_path)).returncode == 2  # not a run directory


def test_a_damaged_run_directory_gets_one_line_naming_the_file(tmp_path):
    f = write_scenario(tmp_path / "rep.yaml", {"name": "rep", "plant": {"horizon": 2.0}, "grid": {"fault": "F2"}})
    run = tmp_path / "run"
    assert run_cli("run", str(f), "--out", str(run)).returncode == 0
    for name, damage in (("metrics.json", b"{"), ("trajectory.npz", b"PK\x03\x04 truncated"), ("events.jsonl", b"[1,\n")):
        good = (run / name).read_bytes()
        (run / name).write_bytes(damage)
        r = run_cli("report", str(run))
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and name in r.stderr and "Traceback" not in r.stderr, r.stderr
        (run / name).write_bytes(good)
    assert run_cli("report", str(run)).returncode == 0
