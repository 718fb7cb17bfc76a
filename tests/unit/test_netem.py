"""The link emulator: every fault kind changes delivery exactly as specified (pure, no shells)."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fedgrid.testbed.contracts.netem import LinkEmulator, LinkFault

STEPS = range(2000)


def fates(emulator, src="center", dst="G3", kind="cmd", dt=0.01):
    return [emulator.deliveries(src, dst, kind, step=k, t=k * dt) for k in STEPS]


def test_no_fault_delivers_everything_on_time():
    assert all(f == [0] for f in fates(LinkEmulator([], seed=0)))


def test_link_down_loses_exactly_the_window_both_ways():
    em = LinkEmulator([LinkFault("link_down", "G3<->center", window=(1.0, 6.0))], seed=0)
    lost = [k for k, f in zip(STEPS, fates(em)) if f == []]
    assert lost == list(range(100, 600))
    assert [k for k, f in zip(STEPS, fates(em, "G3", "center", "act")) if f == []] == list(range(100, 600))
    assert all(f == [0] for f in fates(em, "center", "G4"))  # another agent's link is up


def test_a_one_way_link_fault_leaves_the_other_direction():
    em = LinkEmulator([LinkFault("link_down", "center->G3")], seed=0)
    assert all(f == [] for f in fates(em, "center", "G3"))
    assert all(f == [0] for f in fates(em, "G3", "center"))


def test_loss_drops_about_p_and_is_the_same_for_the_same_seed():
    faults = [LinkFault("loss", "*<->aggregator", p=0.2)]
    a = fates(LinkEmulator(faults, seed=7), "G5", "aggregator", "fl_update")
    b = fates(LinkEmulator(faults, seed=7), "G5", "aggregator", "fl_update")
    c = fates(LinkEmulator(faults, seed=8), "G5", "aggregator", "fl_update")
    lost = sum(f == [] for f in a)
    assert a == b and a != c
    assert 320 <= lost <= 480  # 2000 x 0.2 = 400, +-4 sigma
    assert all(f in ([], [0]) for f in a)


def test_latency_and_jitter_delay_by_steps():
    assert set(map(tuple, fates(LinkEmulator([LinkFault("latency", "center<->G*", steps=3)], 0)))) == {(3,)}
    jit = fates(LinkEmulator([LinkFault("jitter", "center<->G3", steps=4)], 0))
    delays = {f[0] for f in jit}
    assert delays == {0, 1, 2, 3, 4}
    both = fates(LinkEmulator([LinkFault("latency", "center<->G3", steps=2), LinkFault("jitter", "center<->G3", steps=1)], 0))
    assert {f[0] for f in both} == {2, 3}


def test_duplicate_and_reorder():
    dup = fates(LinkEmulator([LinkFault("duplicate", "center<->G3", p=1.0)], 0))
    assert all(f == [0, 0] for f in dup)
    half = fates(LinkEmulator([LinkFault("duplicate", "center<->G3", p=0.5)], 0))
    assert 800 <= sum(len(f) == 2 for f in half) <= 1200
    late = fates(LinkEmulator([LinkFault("reorder", "center<->G3", p=0.25)], 0))
    assert {tuple(f) for f in late} == {(0,), (1,)} and 380 <= sum(f == [1] for f in late) <= 620


def test_rounds_windows_apply_to_training_messages():
    em = LinkEmulator([LinkFault("link_down", "*<->aggregator", rounds=(3, 5))], seed=0)
    got = [em.deliveries("aggregator", "G2", "fl_global", rnd=r) for r in range(1, 9)]
    assert got == [[0], [0], [], [], [], [0], [0], [0]]


def test_bad_faults_are_refused():
    with pytest.raises(ValueError):
        LinkFault("explode", "G3<->center")
    with pytest.raises(ValueError):
        LinkFault("loss", "G3<->center", p=1.5)
    with pytest.raises(ValueError):
        LinkFault("loss", "G3 center")


@given(st.integers(0, 2**31), st.integers(0, 10**6), st.floats(0, 1))
def test_a_message_fate_depends_only_on_its_identity(seed, step, p):
    em = LinkEmulator([LinkFault("loss", "*<->*", p=p), LinkFault("jitter", "*<->*", steps=5)], seed)
    first = em.deliveries("G9", "center", "act", step=step, t=step * 0.01)
    for _ in range(3):
        em.deliveries("G2", "center", "act", step=step + 1)  # other traffic in between changes nothing
    assert em.deliveries("G9", "center", "act", step=step, t=step * 0.01) == first
