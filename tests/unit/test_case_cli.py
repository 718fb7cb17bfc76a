"""``testbed case import`` and ``testbed case list`` (in process): a PSS/E pair becomes a case
folder that ``grid.case`` names, with a fault library by the heaviest-line rule; a file that
cannot be used is one line, exit 2."""

from importlib import resources

import pytest

from fedgrid.plant.importers.fault_library import heaviest_line_faults
from fedgrid.plant.network import load_case
from fedgrid.testbed.contracts.scenario import ScenarioError, parse_scenario
from fedgrid.testbed.tools.cli import main

KUNDUR = resources.files("fedgrid.plant.data.kundur") / "source"


def test_import_writes_a_case_folder_a_scenario_can_name(tmp_path, capsys):
    out = tmp_path / "two_area"
    assert main(["case", "import", str(KUNDUR / "kundur.raw"), str(KUNDUR / "kundur_full.dyr"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "10 buses, 4 machines, 15 branches" in text and "reference machine (largest H): G1" in text
    assert "warning: kundur_full.dyr: 4 EXDC2 records ignored" in text
    case, shipped = load_case(out), load_case("kundur")
    assert case.inertia_s.tolist() == shipped.inertia_s.tolist() and case.xd_prime.tolist() == shipped.xd_prime.tolist()
    # the heaviest loaded lines, at least 3 branches apart: 6-7 (701 MW) and 9-10 (348 MW)
    assert {n: (s.bus, s.trip) for n, s in case.faults.items()} == {"F1": (6, ((6, 7),)), "F2": (9, ((9, 10),))}
    assert case.faults == heaviest_line_faults(shipped)
    sc = parse_scenario({"name": "k", "grid": {"case": str(out), "fault": "F2"}, "deployment": {"default": "dpfl"}})
    assert sc.generators == ("G1", "G2", "G3", "G4") and sc.reference == "G1" and sc.agents == ("G2", "G3", "G4")
    assert "README.md" in {p.name for p in out.iterdir()} and (out / "source" / "kundur.raw").exists()


def test_import_keeps_a_fault_library_the_folder_has(tmp_path, capsys):
    out = tmp_path / "k"
    out.mkdir()
    (out / "faults.csv").write_text("name,bus,trip\nX1,7,7-8\n")
    assert main(["case", "import", str(KUNDUR / "kundur.raw"), str(KUNDUR / "kundur_full.dyr"), "--out", str(out)]) == 0
    assert "fault library: X1 bus 7 trip 7-8" in capsys.readouterr().out
    assert list(load_case(out).faults) == ["X1"]


@pytest.mark.parametrize("files,says", [
    (["only.dyr"], "one network file (.raw or .m) expected, got 0"),
    (["kundur.raw"], "kundur.raw: power-flow data hold no machine data"),
    (["notes.txt"], "unknown kind of file"),
])
def test_a_case_that_cannot_be_used_is_one_line_and_exit_2(tmp_path, capsys, files, says):
    paths = []
    for f in files:
        p = tmp_path / f
        p.write_text((KUNDUR / f).read_text() if f == "kundur.raw" else "nothing\n")
        paths.append(str(p))
    assert main(["case", "import", *paths, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1


def test_list_names_every_shipped_case(capsys):
    assert main(["case", "list"]) == 0
    text = capsys.readouterr().out
    assert "| kundur | 10 | 4 | F1, F2, F3, F4, F5 | G1 |" in text
    assert "| npcc | 140 | 46 |" in text and "| ieee39 | 39 | 10 | F1, F2, F3, F4, F5, T1, T2, T3, T4 | G1 |" in text


def test_grid_case_may_name_the_source_files(tmp_path, monkeypatch):
    """``grid.case: [kundur.raw, kundur_full.dyr]`` (relative to the scenario file): converted
    once into a cached folder (by the files' contents), which the resolved scenario names."""
    import shutil

    from fedgrid.testbed.contracts.scenario import load_scenario

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    for f in ("kundur.raw", "kundur_full.dyr"):
        shutil.copyfile(KUNDUR / f, tmp_path / f)
    (tmp_path / "s.yaml").write_text("name: k\ngrid: {case: [kundur.raw, kundur_full.dyr], fault: F1}\n")
    sc = load_scenario(tmp_path / "s.yaml")
    folder = tmp_path / "cache" / "fedgrid" / "cases"
    [converted] = list(folder.iterdir())
    assert sc.case == str(converted) and converted.name.startswith("kundur-")
    assert load_case(converted).inertia_s.tolist() == load_case("kundur").inertia_s.tolist()
    assert sc.generators == ("G1", "G2", "G3", "G4") and sc.fault.bus == 6  # F1 of the heaviest-line rule
    assert load_scenario(tmp_path / "s.yaml").case == sc.case and len(list(folder.iterdir())) == 1  # made once
    (tmp_path / "t.yaml").write_text("name: k\ngrid: {case: [kundur.raw], fault: F1}\n")
    with pytest.raises(ScenarioError, match="grid.case: expected .*power-flow data hold no machine data"):
        load_scenario(tmp_path / "t.yaml")


@pytest.mark.parametrize("table,says", [
    ("bus,trip\n7,7-8\n", "a header with name,bus,trip expected"),
    ("name,bus,trip\nX,7\n", "line 2: 3 values expected, found 2"),
    ("name,bus,trip\nX,seven,7-8\n", "line 2: bus a whole number and trip a-b"),
    ("name,bus,trip\nX,7,7-8-9\n", "line 2: a new name and pairs of buses expected"),
    ("name,bus,trip\nX,7,7-8\nX,8,7-8\n", "line 3: a new name"),
    ("name,bus,trip\nX,77,7-8\n", "fault X's bus or lines are not in the case"),
    ("name,bus,trip\nX,7,7-9\n", "fault X's bus or lines are not in the case"),
])
def test_a_malformed_fault_library_is_one_line(tmp_path, table, says):
    import shutil

    from fedgrid.plant.network import CaseError

    case = tmp_path / "k"
    shutil.copytree(resources.files("fedgrid.plant.data.kundur"), case, ignore=shutil.ignore_patterns("source", "__*"))
    (case / "faults.csv").write_text(table)
    with pytest.raises(CaseError, match=says) as info:
        load_case(case)
    assert "\n" not in str(info.value)
