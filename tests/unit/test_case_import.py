"""The readers of MATPOWER and PSS/E cases (``fedgrid.plant.importers``): hand-written snippets
give the table values worked out by hand, every problem is a one-line CaseError, the shipped
ANDES cases equal a fresh conversion of their source files, and the power flow of every
shipped case agrees with PYPOWER's."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fedgrid.plant.importers import build_tables, import_case, read_dyr, read_matpower, read_raw
from fedgrid.plant.importers.folder import convert
from fedgrid.plant.model import GridModel
from fedgrid.plant.network import SHIPPED_CASES, CaseError, case_folder, load_case
from fedgrid.plant.powerflow import solve_power_flow

# A 3-bus PSS/E v33 case: slack 1 (220 kV) -- transformer -- PV bus 2 (110 kV, two machines)
# == two parallel lines == PQ bus 3 (a load with all three parts, a fixed and a switched shunt).
RAW33 = """\
0,   100.00, 33, 0, 1, 60.00     / PSS(R)E 33 RAW, hand-written
THREE BUSES, ONE TRANSFORMER
SECOND TITLE LINE
     1,'ONE, A/B    ', 220.0000,3,   1,   1,   1,1.02000,   0.0000,1.10000,0.90000,1.10000,0.90000
     2,'TWO         ', 110.0000,2,   1,   1,   1,1.01000,  -2.0000,1.10000,0.90000,1.10000,0.90000
     3,'THREE       ', 110.0000,1,   1,   1,   1,0.99000,  -4.0000,1.05000,0.95000,1.10000,0.90000
0 / END OF BUS DATA, BEGIN LOAD DATA
     3,'1 ',1,   1,   1,    50.000,    20.000,     5.000,     2.000,     3.000,    -4.000,   1,1,0
     3,'2 ',0,   1,   1,   999.000,   999.000,     0.000,     0.000,     0.000,     0.000,   1,1,0
0 / END OF LOAD DATA, BEGIN FIXED SHUNT DATA
     3,'1 ',1,     1.000,    10.000
0 / END OF FIXED SHUNT DATA, BEGIN GENERATOR DATA
     1,'1 ',     0.000,     0.000,   999.000,  -999.000,1.02000,     0,   200.000, 0.00000E+0, 3.00000E-1, 0.00000E+0, 0.00000E+0,1.00000,1,  100.0,   300.000,     0.000,   1,1.0000
     2,'1 ',    40.000,     5.000,    50.000,   -50.000,1.01000,     0,    50.000, 0.00000E+0, 2.50000E-1, 0.00000E+0, 0.00000E+0,1.00000,1,  100.0,    60.000,     0.000,   1,1.0000
     2,'2 ',    10.000,     1.000,    20.000,   -20.000,1.01000,     0,    50.000, 0.00000E+0, 2.00000E-1, 0.00000E+0, 0.00000E+0,1.00000,1,  100.0,    30.000,     0.000,   1,1.0000
0 / END OF GENERATOR DATA, BEGIN BRANCH DATA
     2,     3,'1 ', 1.00000E-2, 1.00000E-1,   0.02000,  100.00,  100.00,    0.00,  0.00000,  0.00000,  0.00000,  0.00000,1,1,   0.00,   1,1.0000
     2,    -3,'2 ', 2.00000E-2, 2.00000E-1,   0.04000,  100.00,  100.00,    0.00,  0.00000,  0.00000,  0.00000,  0.00000,1,1,   0.00,   1,1.0000
0 / END OF BRANCH DATA, BEGIN TRANSFORMER DATA
     1,     2,     0,'1 ',1,1,1, 1.00000E-3,-2.00000E-3,2,'T1          ',1,   1,1.0000,   0,1.0000,   0,1.0000,   0,1.0000,'            '
 1.00000E-3, 5.00000E-2,   100.00
1.05000,   0.000,   5.000,   100.00,   100.00,   100.00, 0,      0, 1.10000, 0.90000, 1.10000, 0.90000,  33, 0, 0.00000, 0.00000,  0.00000
0.98000,   0.000
0 / END OF TRANSFORMER DATA, BEGIN AREA DATA
   1,     1,     0.000,    10.000,'AREA 1      '
0 / END OF AREA DATA, BEGIN TWO-TERMINAL DC DATA
0 / END OF TWO-TERMINAL DC DATA, BEGIN VSC DC LINE DATA
0 / END OF VSC DC LINE DATA, BEGIN IMPEDANCE CORRECTION DATA
0 / END OF IMPEDANCE CORRECTION DATA, BEGIN MULTI-TERMINAL DC DATA
0 / END OF MULTI-TERMINAL DC DATA, BEGIN MULTI-SECTION LINE DATA
0 / END OF MULTI-SECTION LINE DATA, BEGIN ZONE DATA
   1,'ZONE/1, "A"'
0 / END OF ZONE DATA, BEGIN INTER-AREA TRANSFER DATA
0 / END OF INTER-AREA TRANSFER DATA, BEGIN OWNER DATA
   1,'OWNER 1     '
0 / END OF OWNER DATA, BEGIN FACTS DEVICE DATA
0 / END OF FACTS DEVICE DATA, BEGIN SWITCHED SHUNT DATA
     3,1,0,1,1.05000,0.95000,     0,  100.0,'            ',   12.50,  1,  12.50
0 / END OF SWITCHED SHUNT DATA, BEGIN GNE DEVICE DATA
0 / END OF GNE DEVICE DATA, BEGIN INDUCTION MACHINE DATA
0 / END OF INDUCTION MACHINE DATA
Q
"""
XFMR_CW1 = """\
     1,     2,     0,'1 ',1,1,1, 1.00000E-3,-2.00000E-3,2,'T1          ',1,   1,1.0000,   0,1.0000,   0,1.0000,   0,1.0000,'            '
 1.00000E-3, 5.00000E-2,   100.00
1.05000,   0.000,   5.000,   100.00,   100.00,   100.00, 0,      0, 1.10000, 0.90000, 1.10000, 0.90000,  33, 0, 0.00000, 0.00000,  0.00000
0.98000,   0.000
"""
# CW = 2 (windings in kV: 231 kV on the 220 kV bus, 121 kV on the 110 kV bus), CZ = 2 (Z on 200 MVA)
XFMR_CW2 = """\
     1,     2,     0,'1 ',2,2,1, 0.0, 0.0,2,'T1',1,   1,1.0000
 2.00000E-3, 1.00000E-1,   200.00
231.000,   0.000,   0.000,   100.00,   100.00,   100.00, 0,      0, 1.10000, 0.90000, 1.10000, 0.90000,  33, 0, 0.00000, 0.00000,  0.00000
121.000,   0.000
"""
# three windings 1-2-3 (CW = CZ = CM = 1) instead of the transformer 1-2
XFMR_3W = """\
     1,     2,     3,'1 ',1,1,1, 0.0, 0.0,2,'T3W',1,   1,1.0000
 1.0E-3, 0.10, 100.0, 2.0E-3, 0.08, 100.0, 3.0E-3, 0.12, 100.0, 1.01, -1.0
1.02, 0.0, 0.0, 100, 100, 100, 0, 0, 1.1, 0.9, 1.1, 0.9, 33, 0, 0, 0, 0
1.00, 0.0, 0.0, 100, 100, 100, 0, 0, 1.1, 0.9, 1.1, 0.9, 33, 0, 0, 0, 0
0.99, 0.0, 0.0, 100, 100, 100, 0, 0, 1.1, 0.9, 1.1, 0.9, 33, 0, 0, 0, 0
"""
DYR = """\
      1 'GENROU' 1     8.0000      0.30000E-01  0.40000      0.50000E-01
          6.5000       0.0000       1.8000       1.7000      0.30000
         0.55000      0.25000      0.60000E-01   0.0000       0.0000    /
      1 'EXDC2 ' 1    0.20000E-01   20.000      0.20000E-01   1.0000
          1.0000       5.2000      -4.1600       1.0000      0.83000 /
      2 'GENROU' '1' 6.0 0.03 0.4 0.05 4.0 0.0 1.8 1.7 0.25 0.5 0.2 0.1 0.0 0.0 /  a comment
      2 'GENCLS' 2   3.0  1.5 /
      2 'EXDC2 ' 1  0.02 20 /
   Line 'Toggle' Line_1     2.0  /
"""
TINY_M = """\
function mpc = tiny
%TINY  three buses, hand-written (MATPOWER format)
mpc.version = '2';
%% system MVA base
mpc.baseMVA = 100;  % MVA

%% bus data
%	bus_i	type	Pd	Qd	Gs	Bs	area	Vm	Va	baseKV	zone	Vmax	Vmin
mpc.bus = [
	1	3	0	0	0	0	1	1.04	0	230	1	1.1	0.9;
	2	2	0	0	0	0	1	1.025	2.5	230	1	1.1	0.9
	3, 1, 90, 30, 0, 5, 1, 0.99, -1.5, 230, 1, 1.1, 0.9;	% commas, a row ending with ;

];

%% generator data: 10 columns, the second row split over two lines
mpc.gen = [
	1	0	0	300	-300	1.04	100	1	250	10;
	2	163	0	300	-300	1.025 ...   continued
		200	1	300	10;
	3	0	0	0	0	1	100	0	0	0;	% out of service
];

%% branch data: 11 columns
mpc.branch = [
	1	3	0.01	0.085	0.176	250	250	250	0	0	1;
	2	3	0	0.0625	0	250	250	250	1.05	3	1;
	2	3	0	0.0625	0	250	250	250	1.05	3	0;
];
mpc.gencost = [2 0 0 3 0.1 5 0];
mpc.bus_name = { 'A % not a comment'; 'B ]'; 'C' };
"""
TINY_DYR = """\
1 'GENROU' 1 8 0.03 0.4 0.05 5.0 0 1.8 1.7 0.3 0.55 0.25 0.06 0 0 /
2 'GENSAL' 1 5 0.05 0.1 3.0 0 1.2 0.8 0.35 0.25 0.15 0 0 /
"""


def tables_of(raw: str = RAW33, dyr: str = DYR):
    machines, warnings = read_dyr(dyr, "case.dyr")
    return build_tables(read_raw(raw, "case.raw"), machines, "case.dyr", tuple(warnings))


def rows(table) -> list[dict]:
    return [dict(zip(table.columns, r)) for r in table.rows]


def test_raw_v33_tables_are_the_hand_conversion():
    t = tables_of()
    assert t.base_mva == 100.0 and t.frequency_hz == 60.0 and t.title == "THREE BUSES, ONE TRANSFORMER / SECOND TITLE LINE"
    bus = {r["bus_i"]: r for r in rows(t.bus)}
    assert [r["type"] for r in bus.values()] == [3, 2, 1]
    # load 50 + j20 (constant power) + 5 + j2 (constant current, at 1 pu); 3 - j4 MW/Mvar (YP, YQ)
    # at 1 pu and the fixed shunt 1 + j10 into Gs, Bs; the switched shunt's BINIT 12.5 Mvar into Bs
    assert (bus[3]["Pd"], bus[3]["Qd"], bus[3]["Gs"], bus[3]["Bs"]) == (55.0, 22.0, 4.0, 18.5)
    assert (bus[3]["Vm"], bus[3]["Va"], bus[3]["Vmax"], bus[3]["Vmin"], bus[3]["baseKV"]) == (0.99, -4.0, 1.05, 0.95, 110.0)
    # the transformer's magnetizing admittance 0.001 - j0.002 pu (CM = 1) at its winding-1 bus
    assert (bus[1]["Gs"], bus[1]["Bs"]) == (pytest.approx(0.1), pytest.approx(-0.2))
    br = rows(t.branch)
    assert [(r["fbus"], r["tbus"], r["ckt"]) for r in br] == [(2, 3, 1), (2, 3, 2), (1, 2, 1)]
    assert (br[1]["r"], br[1]["x"], br[1]["b"], br[1]["ratio"]) == (0.02, 0.2, 0.04, 0.0)  # J = -3: the metered end
    # CW = 1, CZ = 1: ratio WINDV1/WINDV2 = 1.05/0.98, Z on 100 MVA times WINDV2^2, shift ANG1
    assert br[2]["ratio"] == pytest.approx(1.05 / 0.98, rel=1e-15) and br[2]["angle"] == 5.0
    assert (br[2]["r"], br[2]["x"]) == (pytest.approx(0.001 * 0.9604), pytest.approx(0.05 * 0.9604))
    gen = rows(t.gen)
    assert [r["bus"] for r in gen] == [1, 2]
    # bus 2's two generators merged: P, Q and their limits summed, MBASE summed
    assert (gen[1]["Pg"], gen[1]["Qg"], gen[1]["Qmax"], gen[1]["Qmin"], gen[1]["Pmax"], gen[1]["mBase"]) == \
        (50.0, 6.0, 70.0, -70.0, 90.0, 100.0)
    dyn = rows(t.gen_dynamics)
    # G1: GENROU H 6.5 s, X'd 0.3 pu on 200 MVA -> 13 s, 0.15 pu on 100 MVA
    assert (dyn[0]["gen"], dyn[0]["bus"], dyn[0]["H_s"], dyn[0]["xd_prime_pu"], dyn[0]["units"]) == (1, 1, 13.0, 0.15, 1)
    # G2: GENROU H 4 s, X'd 0.25 on 50 MVA (2 s, 0.5 pu) with GENCLS H 3 s, ZX 0.2 on 50 MVA (1.5 s, 0.4 pu)
    assert (dyn[1]["H_s"], dyn[1]["units"], dyn[1]["mbase_mva"]) == (3.5, 2, 100.0)
    assert dyn[1]["xd_prime_pu"] == pytest.approx(1 / (1 / 0.5 + 1 / 0.4), rel=1e-15)
    m = rows(t.machines)
    assert [(r["gen"], r["id"], r["model"], r["xd_prime_from"]) for r in m] == \
        [(1, "1", "GENROU", "X'd"), (2, "1", "GENROU", "X'd"), (2, "2", "GENCLS", "ZSORCE ZX")]
    assert (m[2]["H_s"], m[2]["xd_prime_pu"], m[2]["D_mbase_pu"]) == (1.5, 0.4, 1.5)
    assert t.warnings == (
        "case.raw: 1 loads have constant-current parts (IP 5 MW, IQ 2 Mvar in all): added to the constant-power load as at 1 pu",
        "case.raw: 1 transformers have a magnetizing admittance: added to their winding-1 bus's shunt",
        "case.raw: 1 switched shunts with voltage control (MODSW != 0): held at BINIT",
        "case.dyr: 2 EXDC2 records ignored (not a synchronous-machine model)",
        "case.dyr: 1 Toggle record ignored (not a synchronous-machine model)",
        "generators merged into one equivalent machine at 1 buses (2 (1+2)): H summed on the system base, x'_d in "
        "parallel, P and Q summed")


def test_raw_transformer_codes_cw2_cz2_and_three_windings():
    br = rows(tables_of(RAW33.replace(XFMR_CW1, XFMR_CW2)).branch)[2]
    # t1 = 231/220 = 1.05, t2 = 121/110 = 1.1; Z = (0.002 + j0.1) * 100/200 on 100 MVA, times t2^2
    assert br["ratio"] == pytest.approx(1.05 / 1.1, rel=1e-14) and br["angle"] == 0.0
    assert (br["r"], br["x"]) == (pytest.approx(0.001 * 1.21, rel=1e-14), pytest.approx(0.05 * 1.21, rel=1e-14))
    t = tables_of(RAW33.replace(XFMR_CW1, XFMR_3W))
    bus = {r["bus_i"]: r for r in rows(t.bus)}
    assert (bus[11]["type"], bus[11]["Vm"], bus[11]["Va"]) == (1, 1.01, -1.0)  # the star bus: 10^1 + 1
    legs = [r for r in rows(t.branch) if r["tbus"] == 11]
    # Z1 = (Z12 + Z31 - Z23)/2, Z2 = (Z12 + Z23 - Z31)/2, Z3 = (Z23 + Z31 - Z12)/2; ratio WINDVi
    expected = [(1, 0.001, 0.07, 1.02), (2, 0.0, 0.03, 1.0), (3, 0.002, 0.05, 0.99)]
    for leg, (f, r, x, tap) in zip(legs, expected, strict=True):
        assert leg["fbus"] == f and leg["ratio"] == tap
        assert leg["r"] == pytest.approx(r, abs=1e-15) and leg["x"] == pytest.approx(x, abs=1e-15)
    assert any("star buses 11..11" in w for w in t.warnings)


# CW = 3 (ratios in pu of NOMV: 1.0 of 231 kV on the 220 kV bus), CZ = 3 (load loss 0.2 MW, |Z| 0.1 pu on
# 200 MVA and 231 kV), CM = 2 (no-load loss 0.1 MW, exciting current 0.01 pu on 200 MVA and 231 kV)
XFMR_CW3 = """\
     1,     2,     0,'1 ',3,3,2, 100000.0, 0.01,2,'T1',1,   1,1.0000
 200000.0, 0.1,   200.00
1.0,   231.000,   0.000,   100.00,   100.00,   100.00, 0,      0, 1.10000, 0.90000, 1.10000, 0.90000,  33, 0, 0.00000, 0.00000,  0.00000
1.0,   0.000
"""


def test_raw_transformer_codes_cw3_cz3_cm2():
    t = tables_of(RAW33.replace(XFMR_CW1, XFMR_CW3))
    br = rows(t.branch)[2]
    assert br["ratio"] == pytest.approx(1.05, rel=1e-14)  # 1.0 * 231 / 220
    factor = (231 / 220) ** 2 * 100 / 200  # Z on 200 MVA and 231 kV -> 100 MVA and 220 kV
    assert br["r"] == pytest.approx(0.2 / 200 * factor, rel=1e-14)
    assert br["x"] == pytest.approx(math.sqrt(0.1**2 - (0.2 / 200) ** 2) * factor, rel=1e-14)
    bus1 = rows(t.bus)[0]
    g = 0.1 / 100 * (220 / 231) ** 2  # pu on 100 MVA at the 220 kV bus
    y = 0.01 * 200 / 100 * (220 / 231) ** 2
    assert bus1["Gs"] == pytest.approx(100 * g, rel=1e-14)
    assert bus1["Bs"] == pytest.approx(-100 * math.sqrt(y * y - g * g), rel=1e-14)  # inductive


def test_isolated_buses_and_out_of_service_equipment_are_dropped():
    raw = (RAW33.replace("0 / END OF BUS DATA", "     4,'FOUR', 110.0,4\n     5,'FIVE', 110.0,2\n0 / END OF BUS DATA")
           .replace("0 / END OF LOAD DATA", "     4,'1 ',1,   1,   1,    10.000,    1.000\n     5,'1 ',1,   1,   1,    5.0,    1.0\n"
                    "0 / END OF LOAD DATA")
           .replace("0 / END OF GENERATOR DATA", "     4,'1 ',    10.000,     0.000\n     5,'1 ',    10.000,     0.000,"
                    " 9, -9, 1.0, 0, 100, 0, 0.2, 0, 0, 1, 0\n0 / END OF GENERATOR DATA")
           .replace("0 / END OF BRANCH DATA", "     3,     4,'1 ', 0.0, 0.1, 0.0, 0, 0, 0, 0, 0, 0, 0, 0\n"
                    "     3,     5,'1 ', 0.0, 0.1\n0 / END OF BRANCH DATA"))
    t = tables_of(raw)
    assert [(r["bus_i"], r["type"]) for r in rows(t.bus)] == [(1, 3), (2, 2), (3, 1), (5, 1)]
    assert [(r["fbus"], r["tbus"]) for r in rows(t.branch)] == [(2, 3), (2, 3), (3, 5), (1, 2)]
    assert [r["bus"] for r in rows(t.gen)] == [1, 2]
    assert {"case.raw: 1 out-of-service branches dropped",
            "case.raw: 1 isolated buses (type 4) dropped with their loads, shunts and generators: 4",
            "case.raw: PV buses without an in-service generator become PQ: 5"} <= set(t.warnings)
    with pytest.raises(CaseError, match=r"^case.raw:25 \(branch data\): in-service branch 3-4 ends at an isolated bus"):
        tables_of(raw.replace("0.0, 0.1, 0.0, 0, 0, 0, 0, 0, 0, 0, 0", "0.0, 0.1, 0.0, 0, 0, 0, 0, 0, 0, 0, 1"))


def test_dyr_reads_machines_and_ignores_the_rest():
    machines, warnings = read_dyr(DYR, "case.dyr")
    assert [(m.bus, m.id, m.model, m.h_s, m.damping, m.xd_prime) for m in machines] == [
        (1, "1", "GENROU", 6.5, 0.0, 0.3), (2, "1", "GENROU", 4.0, 0.0, 0.25), (2, "2", "GENCLS", 3.0, 1.5, None)]
    assert machines[0].where == "case.dyr:1 (GENROU)" and machines[2].where == "case.dyr:7 (GENCLS)"
    assert warnings == ["case.dyr: 2 EXDC2 records ignored (not a synchronous-machine model)",
                        "case.dyr: 1 Toggle record ignored (not a synchronous-machine model)"]


def test_matpower_m_with_a_dyr(tmp_path):
    net = read_matpower(TINY_M, "tiny.m")
    assert net.base_mva == 100.0 and net.title == "tiny" and len(net.buses) == 3 and len(net.branches) == 3
    (tmp_path / "tiny.m").write_text(TINY_M)
    (tmp_path / "tiny.dyr").write_text(TINY_DYR)
    t = import_case([tmp_path / "tiny.m", tmp_path / "tiny.dyr"])
    assert [s.role for s in t.sources] == ["network: MATPOWER case", "dynamics: PSS/E DYR"]
    bus = rows(t.bus)
    assert [(r["bus_i"], r["type"], r["Pd"], r["Qd"], r["Bs"], r["Vm"], r["Va"]) for r in bus] == [
        (1, 3, 0.0, 0.0, 0.0, 1.04, 0.0), (2, 2, 0.0, 0.0, 0.0, 1.025, 2.5), (3, 1, 90.0, 30.0, 5.0, 0.99, -1.5)]
    gen = rows(t.gen)
    assert [(r["bus"], r["Pg"], r["Vg"], r["mBase"], r["Pmax"], r["status"]) for r in gen] == [
        (1, 0.0, 1.04, 100.0, 250.0, 1), (2, 163.0, 1.025, 200.0, 300.0, 1)]
    br = rows(t.branch)
    assert [(r["fbus"], r["tbus"], r["x"], r["ratio"], r["angle"], r["angmin"], r["angmax"]) for r in br] == [
        (1, 3, 0.085, 0.0, 0.0, -360.0, 360.0), (2, 3, 0.0625, 1.05, 3.0, -360.0, 360.0)]
    # GENROU H 5 s, X'd 0.3 on 100 MVA; GENSAL H 3 s, X'd 0.35 on 200 MVA -> 6 s, 0.175 pu
    assert [(r["bus"], r["H_s"], r["xd_prime_pu"]) for r in rows(t.gen_dynamics)] == [(1, 5.0, 0.3), (2, 6.0, 0.175)]
    assert t.warnings == ("tiny.m: 1 out-of-service branches dropped",)
    convert([tmp_path / "tiny.m", tmp_path / "tiny.dyr"], tmp_path / "case")
    case = load_case(tmp_path / "case")
    assert case.gen_names == ("G1", "G2") and solve_power_flow(case).iterations < 10
    assert (tmp_path / "case" / "source" / "tiny.m").read_text() == TINY_M
    assert "| `source/tiny.m` |" in (tmp_path / "case" / "README.md").read_text()


def _raw_without_gens_in_service():
    return RAW33.replace("1.00000,1,  100.0", "1.00000,0,  100.0")


def _write(tmp_path, name, text):
    (tmp_path / name).write_text(text)
    return tmp_path / name


PROBLEMS = {  # what is wrong -> (raw, dyr, a part of the message)
    "unknown version": (RAW33.replace("100.00, 33, 0", "100.00, 35, 0"), DYR, "case.raw:1 (case identification): PSS/E version 35 is not read"),
    "no version": ("0, 100.0\nT1\nT2\n", DYR, "case.raw:1 (case identification): no REV"),
    "change case": (RAW33.replace("0,   100.00, 33", "1,   100.00, 33"), DYR, "IC = 1 marks a change case"),
    "empty": ("", DYR, "case.raw: empty"),
    "missing sections": (RAW33.split("0 / END OF GENERATOR DATA")[0], DYR, "case.raw: the file ends inside the generator data"),
    "truncated transformer": (RAW33.split("0.98000,   0.000")[0], DYR, "case.raw:20 (transformer data): the file ends inside this record"),
    "undefined bus": (RAW33.replace("     3,'1 ',1,     1.000", "     9,'1 ',1,     1.000"), DYR, "case.raw:11 (fixed shunt data): I = 9 is not a bus"),
    "not a number": (RAW33.replace("50.000,    20.000", "50.000,    2O.000"), DYR, "case.raw:8 (load data): QL (field 7) is not a number: '2O.000'"),
    "machine without dynamic data": (RAW33, DYR.split("      2 'GENCLS'")[0] + "/\n", "case.raw:15 (generator data): generator '2' at bus 2 has no machine model"),
    "island without slack": (RAW33.replace("0 / END OF BUS DATA", "     4,'FOUR', 110.0,1\n0 / END OF BUS DATA"), DYR, "the island of buses 4 (1 buses) has no slack bus"),
    "no machines": (_raw_without_gens_in_service(), DYR, "case.raw: no machines (no in-service generator)"),
    "slack without generator": (RAW33.replace("     1,'1 ',     0.000,     0.000,   999.000,  -999.000,1.02000,     0,   200.000, 0.00000E+0, 3.00000E-1, 0.00000E+0, 0.00000E+0,1.00000,1", "     1,'1 ',     0.000,     0.000,   999.000,  -999.000,1.02000,     0,   200.000, 0.00000E+0, 3.00000E-1, 0.00000E+0, 0.00000E+0,1.00000,0"), DYR, "slack bus 1 has no in-service generator"),
    "generator at a PQ bus": (RAW33.replace("110.0000,2,", "110.0000,1,"), DYR, "a PQ bus (type 1): a machine needs a PV or slack bus"),
    "dyr bus undefined": (RAW33, DYR + "7 'GENCLS' 1 3.0 0.0 /\n", "case.dyr:10 (GENCLS): bus 7 is not in case.raw's bus data"),
    "dyr generator unknown": (RAW33, DYR + "3 'GENCLS' 1 3.0 0.0 /\n", "case.dyr:10 (GENCLS): no generator with ID '1' at bus 3"),
    "dyr twice": (RAW33, DYR + "2 'GENCLS' 2 3.0 0.0 /\n", "case.dyr:10 (GENCLS): a second machine model for generator '2' at bus 2"),
    "dyr unterminated": (RAW33, DYR + "3 'GENCLS' 1 3.0 0.0\n", "case.dyr:10: the record starting here has no '/' ending it"),
    "dyr too few constants": (RAW33, DYR.replace("6.0 0.03 0.4 0.05 4.0 0.0 1.8 1.7 0.25 0.5 0.2 0.1 0.0 0.0", "6.0 0.03 0.4"), "case.dyr:6 (GENROU): no constant 4 of 14"),
    "dyr infinite bus": (RAW33, DYR.replace("3.0  1.5 /", "0.0  1.5 /"), "case.dyr:7 (GENCLS): H = 0 s"),
    "zero impedance line": (RAW33.replace("1.00000E-2, 1.00000E-1", "0.0, 0.0"), DYR, "case.raw:17 (branch data): branch 2-3 has zero impedance"),
    "bad CW": (RAW33.replace("     1,     2,     0,'1 ',1,1,1", "     1,     2,     0,'1 ',4,1,1"), DYR, "case.raw:20 (transformer data): transformer 1-2 has CW = 4"),
}


@pytest.mark.parametrize("problem", PROBLEMS)
def test_every_problem_is_a_one_line_case_error(problem, tmp_path):
    raw, dyr, message = PROBLEMS[problem]
    with pytest.raises(CaseError) as exc:
        import_case([_write(tmp_path, "case.raw", raw), _write(tmp_path, "case.dyr", dyr)])
    assert message in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("files, message", [
    (("missing.raw", "case.dyr"), "missing.raw: cannot be read"),
    (("case.raw",), "case.raw: power-flow data hold no machine data (H, x'_d): give a .dyr with it"),
    (("tiny.m",), "tiny.m: power-flow data hold no machine data"),
    (("case.dyr",), "one network file (.raw or .m) expected, got 0"),
    (("case.raw", "tiny.m", "case.dyr"), "one network file (.raw or .m) expected, got 2: case.raw, tiny.m"),
    (("case.raw", "case.xlsx"), "case.xlsx: unknown kind of file"),
    (("tiny.m", "gencls.dyr"), "tiny.dyr:1 (GENCLS): GENCLS takes x'_d from the generator's ZSORCE (ZX)"),
])
def test_file_problems_are_one_line_case_errors(files, message, tmp_path):
    _write(tmp_path, "case.raw", RAW33)
    _write(tmp_path, "case.dyr", DYR)
    _write(tmp_path, "tiny.m", TINY_M)
    _write(tmp_path, "gencls.dyr", "1 'GENCLS' 1 5.0 0.0 /\n2 'GENCLS' 1 3.0 0.0 /\n")
    with pytest.raises(CaseError) as exc:
        import_case([tmp_path / f for f in files])
    assert message.replace("tiny.dyr", "gencls.dyr") in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("text, message", [
    ("mpc.baseMVA = 100;\nmpc.bus = [1 3 0 0 0 0 1 1 0 230 1 1.1 0.9;\n", "mpc.bus has no closing ']'"),
    ("mpc.bus = [1 3 0 0 0 0 1 1 0 230 1 1.1 0.9];\n", "tiny.m: no mpc.baseMVA"),
    ("mpc.baseMVA = 100;\nmpc.bus = [1 3 0 0 0 0 1 1 0 230 1];\n", "tiny.m:2: mpc.bus has 11 columns, at least 13 needed"),
    ("mpc.baseMVA = 100;\nmpc.bus = [1 3 0 0 0 0 1 1 0 230 1 1.1 0.9; 2 1 0];\n", "tiny.m:2: mpc.bus row with 3 values"),
    (TINY_M.replace("mpc.gencost", "mpc.bus(:, 3) = 0;\nmpc.gencost"), "changes a matrix with MATLAB code"),
    (TINY_M.replace("0.085", "Inf"), "tiny.m:26: mpc.branch: 'Inf' is not a finite number"),
])
def test_matpower_problems(text, message):
    with pytest.raises(CaseError) as exc:
        read_matpower(text, "tiny.m")
    assert message in str(exc.value) and "\n" not in str(exc.value)


NEW_CASES = {"kundur": (10, 4, 15), "npcc": (140, 46, 233), "wecc": (179, 29, 263), "ieee14": (14, 5, 20)}


def _folder(name: str) -> Path:
    return Path(str(case_folder(name)))


@pytest.mark.parametrize("name", NEW_CASES)
def test_shipped_folders_equal_a_fresh_conversion_of_their_sources(name):
    folder = _folder(name)
    tables = import_case(sorted(p for p in (folder / "source").iterdir() if p.suffix in (".raw", ".dyr", ".m")))
    for file, text in tables.files().items():
        assert (folder / file).read_text() == text, f"{name}/{file} differs from a fresh conversion"
    case = load_case(name)
    assert (case.n_bus, case.n_gen, len(case.r)) == NEW_CASES[name]
    assert case.gen_names == tuple(f"G{k}" for k in range(1, case.n_gen + 1))
    model = GridModel.from_case(case)
    assert np.all(np.isfinite(model.machines.e_internal)) and np.all(model.machines.e_internal > 0.9)


@pytest.mark.parametrize("name, dvm, dva_deg", [("kundur", 1e-5, 3e-3), ("npcc", 1e-5, 1e-3), ("wecc", 1e-5, 1e-3)])
def test_converted_power_flows_reproduce_the_stored_solutions(name, dvm, dva_deg):
    case = load_case(name)
    pf = solve_power_flow(case)
    assert np.max(np.abs(pf.vm - case.vm_stored)) < dvm
    assert np.max(np.abs(np.rad2deg(pf.va) - case.va_stored_deg)) < dva_deg


def _ppc(folder: Path) -> dict:
    def table(file):
        body = list(csv.reader((folder / file).read_text().splitlines()))
        return body[0], np.array([[float(v) for v in r] for r in body[1:]])
    bh, bus = table("bus.csv")
    gh, gen = table("gen.csv")
    rh, branch = table("branch.csv")
    g = np.zeros((len(gen), 21))
    g[:, : gen.shape[1]] = gen[:, :21]
    return {"version": "2", "baseMVA": float((folder / "baseMVA.txt").read_text().split()[0]),
            "bus": bus[:, [bh.index(c) for c in ("bus_i", "type", "Pd", "Qd", "Gs", "Bs", "area", "Vm", "Va", "baseKV",
                                                  "zone", "Vmax", "Vmin")]],
            "gen": g,
            "branch": branch[:, [rh.index(c) for c in ("fbus", "tbus", "r", "x", "b", "rateA", "rateB", "rateC", "ratio",
                                                        "angle", "status", "angmin", "angmax")]]}


@pytest.mark.parametrize("name", SHIPPED_CASES)
def test_power_flow_agrees_with_pypower(name):
    pypower = pytest.importorskip("pypower.api")
    case = load_case(name)
    ours = solve_power_flow(case)
    result, ok = pypower.runpf(_ppc(_folder(name)), pypower.ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok
    assert np.max(np.abs(result["bus"][:, 7] - ours.vm)) < 1e-6
    assert np.max(np.abs(np.deg2rad(result["bus"][:, 8]) - ours.va)) < 1e-6


def test_ieee14_stored_solution_has_generators_at_their_reactive_limits():
    """IEEE 14's stored solution holds the machines at buses 2, 3, 6, 8 at Qmax, below VS: the
    power flow here (no reactive limits) differs by 0.031 pu; with the limits (PV -> PQ at Qmax,
    PYPOWER) it is the stored solution."""
    pypower = pytest.importorskip("pypower.api")
    case = load_case("ieee14")
    assert abs(np.max(np.abs(solve_power_flow(case).vm - case.vm_stored)) - 0.03129) < 1e-4
    ppc = _ppc(_folder("ieee14"))
    at_limit = [k for k, b in enumerate(ppc["gen"][:, 0]) if b in (2, 3, 6, 8)]
    assert np.all(ppc["gen"][at_limit, 2] == ppc["gen"][at_limit, 3])  # QG = QT in the .raw
    ppc["bus"][[1, 2, 5, 7], 1] = 1
    result, ok = pypower.runpf(ppc, pypower.ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok and np.max(np.abs(result["bus"][:, 7] - case.vm_stored)) < 2e-5
    assert np.max(np.abs(result["bus"][:, 8] - case.va_stored_deg)) < 3e-3


def test_parallel_circuits_one_trip_opens_one_circuit():
    case = load_case("kundur")
    assert case.circuits[frozenset((7, 8))] == (4, 5, 6)
    assert case.find_branch(8, 7) == 4 and case.find_branch(7, 8, ckt=3) == 6
    assert [int(case.circuit_numbers[k]) for k in (4, 5, 6)] == [1, 2, 3]
    with pytest.raises(KeyError):
        case.find_branch(7, 8, ckt=4)
    with pytest.raises(KeyError):
        case.find_branch(1, 2)
    ieee39 = load_case("ieee39")  # one branch per pair: the old mapping, branch by branch
    old = {frozenset((int(ieee39.bus_ids[f]), int(ieee39.bus_ids[t]))): k
           for k, (f, t) in enumerate(zip(ieee39.f_bus, ieee39.t_bus))}
    assert ieee39.branch_index == old and ieee39.ckt is None and set(ieee39.circuit_numbers) == {1}


def test_parallel_circuit_numbers_are_checked(tmp_path):
    folder = _folder("kundur")
    for f in ("baseMVA.txt", "bus.csv", "gen.csv", "gen_dynamics.csv"):
        (tmp_path / f).write_text((folder / f).read_text())
    text = (folder / "branch.csv").read_text()
    (tmp_path / "branch.csv").write_text(text.replace(",360.0,2\n", ",360.0,1\n", 1))
    with pytest.raises(CaseError, match="ckt must be a whole number >= 1, different for the branches of one bus pair"):
        load_case(tmp_path)


def _mutate(text: str, line: int, op: str, junk: str) -> str:
    lines = text.splitlines()
    i = line % len(lines)
    if op == "drop":
        del lines[i]
    elif op == "dup":
        lines.insert(i, lines[i])
    elif op == "junk":
        lines[i] = junk
    elif op == "splice":
        lines[i] = lines[i][: len(junk)] + junk + lines[i][len(junk) * 2:]
    else:
        lines = lines[:i]
    return "\n".join(lines)


def _mutants(text: str):
    return st.builds(_mutate, st.just(text), st.integers(0, 200), st.sampled_from(["drop", "dup", "junk", "splice", "cut"]),
                     st.text(alphabet="0123456789-+.,/' EeDQ\tx", max_size=12))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1")), _mutants(RAW33)),
       dyr=st.one_of(st.text(max_size=200), _mutants(DYR)))
def test_fuzz_readers_give_tables_or_a_case_error(raw, dyr):
    """Whatever the text, the readers raise CaseError (never another exception) or read it."""
    results = []
    for read, text in ((read_raw, raw), (read_dyr, dyr), (read_matpower, raw)):
        try:
            results.append(read(text, "fuzz"))
        except CaseError as exc:
            assert "\n" not in str(exc)
            results.append(None)
    if results[0] is not None and results[1] is not None:
        try:
            t = build_tables(results[0], results[1][0])
        except CaseError:
            return
        assert all(math.isfinite(v) for r in t.bus.rows + t.branch.rows for v in r)
