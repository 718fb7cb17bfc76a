"""The paper's Table I (inertia weights) and Table IV (hops, weight zones) from the network."""

import pytest

from fedgrid.plant.metrics import hop_distances, inertia_weights, weight_zones
from fedgrid.plant.network import load_ieee39

IEEE39_FAULTS = load_ieee39().faults  # F1..F5, T1..T4 (plant/data/ieee39/faults.csv)

PAPER_WEIGHTS = {"G10": 0.1486, "G3": 0.1266, "G6": 0.1231, "G9": 0.1220, "G2": 0.1072,
                 "G4": 0.1012, "G7": 0.0934, "G5": 0.0920, "G8": 0.0860}
# Table IV: generator -> hops to F1..F5
PAPER_HOPS = {
    "G6": (4, 8, 1, 7, 7), "G7": (4, 8, 2, 7, 7), "G4": (3, 7, 4, 6, 6), "G5": (4, 8, 5, 7, 7),
    "G3": (6, 2, 7, 9, 4), "G8": (4, 7, 7, 3, 5), "G9": (4, 9, 7, 1, 7), "G10": (4, 6, 7, 4, 4),
    "G2": (6, 2, 8, 8, 2),
}
PAPER_ZONES = {  # percent, F1..F5
    "W_close": (0.0, 23.4, 21.6, 12.2, 10.7),
    "W_mod": (76.6, 0.0, 10.1, 23.5, 27.5),
    "W_far": (23.4, 76.6, 68.2, 64.3, 61.8),
}


@pytest.fixture(scope="module")
def case():
    return load_ieee39()


def controlled_inertia(case):
    return {g: float(h) for g, h in zip(case.gen_names, case.inertia_s) if g != "G1"}


def test_inertia_weights(case):
    h = controlled_inertia(case)
    assert round(sum(h.values()), 1) == 282.7
    w = inertia_weights(h)
    assert {g: round(v, 4) for g, v in w.items()} == PAPER_WEIGHTS
    assert abs(sum(w.values()) - 1.0) < 1e-12


def test_hop_table_all_45_entries(case):
    checked = 0
    for j, name in enumerate(("F1", "F2", "F3", "F4", "F5")):
        hops = hop_distances(case, IEEE39_FAULTS[name].bus)
        for g, row in PAPER_HOPS.items():
            assert hops[g] == row[j], (g, name)
            checked += 1
    assert checked == 45


def test_weight_zones(case):
    w = inertia_weights(controlled_inertia(case))
    for j, name in enumerate(("F1", "F2", "F3", "F4", "F5")):
        hops = hop_distances(case, IEEE39_FAULTS[name].bus)
        zones = weight_zones({g: hops[g] for g in w}, w)
        for zone, row in PAPER_ZONES.items():
            assert round(100 * zones[zone], 1) == row[j], (zone, name)
