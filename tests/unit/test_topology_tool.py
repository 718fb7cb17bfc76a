"""``testbed topology`` (testbed/tools/topology.py), in process: IIWFedAvg's column is the
paper's Table I and its zones Table IV's bottom rows, the coupling columns are the strategy's
weights, the areas are slow_coherency_areas'; bad arguments are one line and exit 2."""

import pytest

from fedgrid.plant.coherency import slow_coherency_areas
from fedgrid.plant.network import load_ieee39
from fedgrid.testbed.tools.cli import main
from fedgrid.testbed.tools.topology import tables_text, topology_tables
from tests.unit.test_generators import write_case

# the paper's Table I (w_i) and Table IV's zones (%, F1..F5), as tests/unit/test_paper_tables.py
TABLE_I = {"G10": 0.1486, "G3": 0.1266, "G6": 0.1231, "G9": 0.1220, "G2": 0.1072, "G4": 0.1012, "G7": 0.0934,
           "G5": 0.0920, "G8": 0.0860}
TABLE_IV = {"F1": (0.0, 76.6, 23.4), "F2": (23.4, 0.0, 76.6), "F3": (21.6, 10.1, 68.2), "F4": (12.2, 23.5, 64.3),
            "F5": (10.7, 27.5, 61.8)}


def test_the_tables_of_ieee39():
    case = load_ieee39()
    t = topology_tables(case, "G1", (2, 3, 4))
    assert t["clients"] == tuple(f"G{i}" for i in range(2, 11))
    assert {g: round(w, 4) for g, w in t["weights"]["IIWFedAvg"].items()} == TABLE_I
    for fault, row in TABLE_IV.items():
        z = t["zones"][fault]["IIWFedAvg"]
        assert tuple(round(100 * z[k], 1) for k in ("W_close", "W_mod", "W_far")) == row
    for title in ("coupling", "coupling a=1 b=1", "closeness"):
        assert sum(t["weights"][title].values()) == pytest.approx(1.0, abs=1e-12)
        assert all(sum(z[title].values()) == pytest.approx(1.0, abs=1e-12) for z in t["zones"].values())
    s = t["strength"]
    clients = t["clients"]
    assert t["weights"]["coupling"] == pytest.approx({g: s[g] / sum(s[c] for c in clients) for g in clients}, rel=1e-12)
    c = t["closeness"]
    assert t["weights"]["closeness"] == pytest.approx({g: c[g] / sum(c[k] for k in clients) for g in clients}, rel=1e-12)
    for r in (2, 3, 4):
        assert t["grouping"][r]["areas"] == slow_coherency_areas(case, r)
        hz = t["grouping"][r]["modes_hz"]
        assert len(hz) == r and hz[0] == pytest.approx(0.0, abs=1e-6) and hz == sorted(hz)
    text = tables_text(t)
    assert "| G10 | 42.0 | " in text and "| F3 | 21.6 / 10.1 / 68.2 | " in text
    assert "| 2 | 0: G1; 1: G2, G3, G4, G5, G6, G7, G8, G9, G10 | 0.00, " in text


def test_the_command_on_another_case_and_its_errors(tmp_path, capsys):
    folder = write_case(tmp_path / "three")
    assert main(["topology", str(folder), "--areas", "1,2"]) == 0
    out = capsys.readouterr().out
    assert "Weights over G2, G3 (reference G1)" in out and "| 2 | 0: G1; 1: G2, G3 | 0.00, 1.62 |" in out
    assert "Weight by zone" not in out  # the fault library names IEEE 39's buses
    for argv, message in ((["topology", "--areas", "0"], "--areas: expected comma-separated counts in 1..10"),
                          (["topology", "--areas", "2,x"], "--areas: expected comma-separated counts in 1..10"),
                          (["topology", "--reference", "G11"], "--reference: expected one of G1, G2"),
                          (["topology", str(tmp_path / "none")], "not a folder")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, argv
