"""The watchdog's rules (``testbed.runs.supervision.Watchdog``), pure: observations in, hung
processes out. A healthy process, one waited on by design, is never called hung."""

from hypothesis import given, settings
from hypothesis import strategies as st

from fedgrid.testbed.runs.supervision import SILENT_S, START_S, STOPPED_S, Watchdog

GROUP = ("plant", "center", "agent/G5")


def started(now=0.0) -> Watchdog:
    dog = Watchdog()
    for i, name in enumerate(GROUP):
        dog.started(name, now, pid=100 + i)
    return dog


def beat_all(dog, now, but=()):
    for i, name in enumerate(GROUP):
        if name not in but:
            dog.heard(name, 100 + i, now)


def states(**over):
    return {n: over.get(n.replace("/", "_"), "S") for n in GROUP}


def test_a_process_silent_past_its_bound_is_hung_once_and_named_alone():
    dog = started()
    t = 0.0
    while t < 30:
        beat_all(dog, t, but=("agent/G5",) if t > 5 else ())
        hung = dog.observe(t, states(), True)
        if hung:
            break
        t += 0.05
    assert [n for n, _ in hung] == ["agent/G5"]
    assert SILENT_S <= t - 5 < SILENT_S + 0.2
    assert "no heartbeat for" in hung[0][1] and "state S" in hung[0][1]
    assert dog.observe(t + 1, states(), True) == []  # reported once


def test_the_first_heartbeat_has_the_start_bound():
    dog = started()
    for t in (1.0, START_S - 1):
        beat_all(dog, t, but=("center",))
        assert dog.observe(t, states(), True) == []
    beat_all(dog, START_S + 0.1, but=("center",))
    assert [n for n, _ in dog.observe(START_S + 0.1, states(), True)] == ["center"]


def test_state_T_or_a_freezer_is_the_fast_path():
    dog = started()
    beat_all(dog, 0.0)
    assert dog.observe(0.0, states(center="T"), True, frozen={"agent/G5"}) == []
    beat_all(dog, STOPPED_S)  # beats that were in flight do not excuse a stopped process
    hung = dict(dog.observe(STOPPED_S, states(center="T", agent_G5="D"), True, frozen={"agent/G5"}))
    assert set(hung) == {"center", "agent/G5"}
    assert "state T" in hung["center"] and "cgroup freezer (state D" in hung["agent/G5"]


def test_no_heartbeat_is_judged_while_the_router_is_lost_and_the_clocks_restart_after():
    dog = started()
    beat_all(dog, 0.0)
    assert [n for n, _ in dog.observe(SILENT_S + 1, states(), False)] == []  # lost for 0 s so far
    hung = dog.observe(SILENT_S + 1 + 3.0, states(), False)
    assert [n for n, _ in hung] == ["router"]
    assert dog.observe(SILENT_S + 5, states(), True) == []  # back: nobody is blamed for the silence meanwhile
    assert dog.observe(SILENT_S + 5 + SILENT_S - 0.5, states(), True) == []


def test_every_process_silent_at_once_blames_the_router():
    dog = started()
    beat_all(dog, 0.0)
    hung = dog.observe(SILENT_S + 0.1, states(), True)
    assert [n for n, _ in hung] == ["router"] and "routing nothing" in hung[0][1]


def test_a_heartbeat_of_a_replaced_process_does_not_count():
    dog = started()
    beat_all(dog, 0.0)
    dog.started("agent/G5", 1.0, pid=999)  # restarted
    for t in range(2, int(START_S) + 2):
        dog.heard("agent/G5", 102, float(t))  # the old pid, still publishing from a queue
        beat_all(dog, float(t), but=("agent/G5",))
    assert [n for n, _ in dog.observe(START_S + 1.5, states(), True)] == ["agent/G5"]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, SILENT_S * 0.9), min_size=1, max_size=60),
       st.lists(st.sampled_from(["R", "S", "D"]), min_size=1, max_size=60))
def test_a_process_that_beats_within_its_bound_is_never_hung(gaps, letters):
    """Whatever its gaps below the bound and whatever its state letter (a busy process runs,
    a waiting one sleeps, one reading a file is in D): never called hung."""
    dog = started()
    t = 0.0
    beat_all(dog, t)
    for i, gap in enumerate(gaps):
        for step in range(4):
            now = t + gap * (step + 1) / 4
            assert dog.observe(now, states(agent_G5=letters[i % len(letters)]), True) == []
        t += gap
        beat_all(dog, t)
    assert max(dog.gaps.values()) <= SILENT_S * 0.9 + 1e-9
