"""Every topic a process other than the plant may write is capped at the router, and an honest
sender is never the one dropped: the caps (``access.rate_caps``) cover every key such a
process is granted, derived from ``protocol.TOPICS``; the honest shells' send clock
(``shells.pacing.Pacer``) never puts two messages on one capped key closer than the router
lets through, never drops one and waits at most one interval; the receivers' gate
(``shells.inbox.RateGate``) passes an honest sender's messages and holds a liar to its cap
whatever the number of its sessions; a flapping liveliness token has at most two changes
waiting (``FairInbox.put_peer``)."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fedgrid.testbed.contracts import protocol
from fedgrid.testbed.contracts.access import Secrets, grants, rate_caps
from fedgrid.testbed.contracts.names import PLANT
from fedgrid.testbed.contracts.protocol import PACE_FACTOR, TOPICS, max_hz, pace_interval
from fedgrid.testbed.shells.inbox import GATE_BURST, FairInbox, RateGate
from fedgrid.testbed.shells.pacing import Pacer

SECRETS = Secrets.new("run1", tuple(f"G{i}" for i in range(2, 11)), "G1", hosts=("b", "c"))
TOPIC_SAMPLE = ("act/G5", "cmd/G3", "telemetry/agent/G5", "ctl/ready/center", "fl/update/G5", "events/aggregator",
                "launched/host/b", "pmu/G5", "pdc", "events/plant")


def _caps(how: str) -> dict[str, float]:
    return {r["key_expr"]: r["freq"] for item in rate_caps(SECRETS) if item["messages"] == [how] for r in item["rules"]}


def test_every_row_another_process_than_the_plant_may_write_has_a_cap():
    writable = [t for t in TOPICS if t.writable]
    assert {t.pattern for t in writable} >= {"act/{gen}", "fl/update/{gen}", "telemetry/{role}", "ctl/ready/{role}",
                                             "events/aggregator", "events/orchestrator", "launch/{host}",
                                             "launched/{host}", "cmd/{gen}", "fl/global", "grid", "fl/model"}
    assert [t.pattern for t in writable if t.max_hz is None] == []
    assert [t.pattern for t in TOPICS if t.how == "liveliness"] == ["alive/{role}"]  # coalesced at the receivers


@pytest.mark.parametrize("message, how", [("put", "put"), ("query", "query")])
def test_the_router_caps_every_key_a_process_other_than_the_plant_is_granted(message, how):
    """From the grants (what the router lets each user do), not from a list: a new row, or a
    new user, without a cap fails here."""
    caps = _caps(how)
    for user, by_pair in grants(SECRETS).items():
        keys = by_pair.get((message, "ingress"), set())
        if user == PLANT:
            # the plant's own topics are not capped (a realtime plant catching up sends frames back to back)
            assert not any(k.endswith(t) for k in caps for t in ("/pmu/G2", "/pdc", "/ctl/sync", "/events/plant"))
            continue
        assert keys <= set(caps), (user, sorted(keys - set(caps)))
    assert set(caps.values()) <= {t.max_hz for t in TOPICS}


def test_zenoh_takes_the_caps():
    from fedgrid.testbed.shells.bus import zenoh_config

    items = rate_caps(SECRETS)
    assert [i["messages"] for i in items] == [["put"], ["query"]] and all(i["flows"] == ["ingress"] for i in items)
    zenoh_config("router", listen="tcp/127.0.0.1:0", downsampling=items)


def test_the_pace_is_twice_the_router_s_spacing_and_the_plant_s_keys_have_none():
    assert pace_interval("act/G5") == PACE_FACTOR / protocol.STEP_HZ
    assert pace_interval("telemetry/agent/G5") == PACE_FACTOR / protocol.TELEMETRY_HZ
    assert pace_interval("grid", "query") == PACE_FACTOR / protocol.QUERY_HZ
    assert all(pace_interval(t) is None for t in ("pmu/G5", "pdc", "ctl/sync", "ctl/end", "grid", "events/plant"))
    assert max_hz("events/orchestrator") == protocol.EVENTS_HZ


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now

    def sleep(self, s):
        assert 0.0 < s
        self.now += s


requests = st.lists(st.tuples(st.floats(0.0, 0.3), st.sampled_from(TOPIC_SAMPLE)), max_size=60)


@settings(max_examples=200, deadline=None)
@given(requests)
def test_the_pacer_never_puts_two_closer_than_its_interval_never_drops_and_waits_at_most_one(reqs):
    clock = FakeClock()
    pacer = Pacer(clock=clock, sleep=clock.sleep)
    sent: dict[str, list[float]] = {}
    for gap, topic in reqs:
        clock.now += gap
        asked = clock.now
        waited = pacer.wait(topic)
        sent.setdefault(topic, []).append(clock.now)
        interval = pace_interval(topic)
        assert waited == pytest.approx(clock.now - asked, abs=1e-12)
        assert waited <= (interval or 0.0) + 1e-12  # bounded: one interval at most
    assert sum(map(len, sent.values())) == len(reqs)  # nothing dropped
    for topic, times in sent.items():
        interval = pace_interval(topic)
        if interval is None:
            continue
        assert all(b - a >= interval * (1 - 1e-9) for a, b in zip(times, times[1:])), topic


def _router_passes(arrivals: list[float], hz: float) -> int:
    """Zenoh's downsampling on one key: a message passes if at least 1 / hz after the last one that passed."""
    passed, last = 0, None
    for t in arrivals:
        if last is None or t - last >= 1.0 / hz:
            passed, last = passed + 1, t
    return passed


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 0.05), min_size=1, max_size=40), st.data(), st.sampled_from(TOPIC_SAMPLE[:7]))
def test_paced_messages_pass_the_router_despite_jitter_below_the_slack(gaps, data, topic):
    """Sent PACE_FACTOR / max_hz apart, each delayed on the way by less than the slack
    ((PACE_FACTOR - 1) / max_hz, the order kept as on one TCP link): the router drops none."""
    clock = FakeClock()
    pacer = Pacer(clock=clock, sleep=clock.sleep)
    hz = max_hz(topic)
    slack = (PACE_FACTOR - 1.0) / hz
    arrivals, last = [], 0.0
    for gap in gaps:
        clock.now += gap
        pacer.wait(topic)
        delay = data.draw(st.floats(0.0, slack * 0.999))
        last = max(last, clock.now + delay)
        arrivals.append(last)
    assert _router_passes(arrivals, hz) == len(gaps)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=100), st.integers(1, GATE_BURST),
       st.sampled_from(TOPIC_SAMPLE[:7]))
def test_the_gate_passes_an_honest_sender_even_squeezed_together(gaps, squeeze, topic):
    """Paced at PACE_FACTOR / max_hz, then any ``squeeze`` consecutive ones arriving at once
    (batched on the way): every one passes the receiver's gate."""
    hz = max_hz(topic)
    sent, t = [], 0.0
    for g in gaps:
        t = max(t + g, (sent[-1] + PACE_FACTOR / hz) if sent else 0.0)
        sent.append(t)
    arrivals = [sent[min(len(sent) - 1, (i // squeeze) * squeeze + squeeze - 1)] for i in range(len(sent))]
    gate = RateGate("tb/r/")
    assert all(gate.allow(f"tb/r/{topic}", a) for a in arrivals)


def test_the_gate_holds_a_flood_to_its_cap_however_many_sessions_send_it():
    gate = RateGate("tb/r/")
    hz = max_hz("telemetry/agent/G5")
    passed = sum(gate.allow("tb/r/telemetry/agent/G5", i * 1e-5) for i in range(200_000))  # 100 000 a second for 2 s
    assert passed <= GATE_BURST + hz * 2.0 + 1
    assert all(gate.allow("tb/r/pmu/G5", 0.0) for _ in range(1000))  # an uncapped key: always


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["alive/agent/G5", "alive/center"]), st.booleans()), max_size=200))
def test_a_flapping_token_has_at_most_two_changes_waiting_the_first_and_the_last(changes):
    inbox = FairInbox()
    for peer, alive in changes:
        inbox.put_peer(peer, alive, (peer, alive))
    got = []
    while (item := inbox.get(0.0)) is not None:
        got.append(item)
    for peer in ("alive/agent/G5", "alive/center"):
        sent = [a for p, a in changes if p == peer]
        mine = [a for p, a in got if p == peer]
        assert len(mine) <= 2 and bool(mine) == bool(sent)
        if sent:
            assert mine[-1] == sent[-1] and mine[0] == sent[0]  # the first change and the state now
    assert len(inbox) == 0


def test_liveliness_is_served_before_every_lane():
    inbox = FairInbox()
    inbox.put("tb/r/act/G5", "action")
    inbox.put_peer("alive/agent/G6", False, "G6 gone")
    assert inbox.get(0.0) == "G6 gone" and inbox.get(0.0) == "action"
