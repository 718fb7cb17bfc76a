"""The router's rate caps (``access.rate_caps``) on a real embedded router, as ``testbed up``
starts it: agent G5, signed in with its own credential, puts stale actions on ``act/G5`` as
fast as one process can for at least 1 s and ``STEPS`` lockstep steps of G6 and the plant (a
frame on ``pmu/G6``, G6's action on ``act/G6``, the next frame). The plant's session receives at
most ``STEP_HZ`` a second of G5's (the router drops the rest on arrival, before they queue on
the plant's link) and every one of G6's, none behind a flood: while a frame and its action
travel, no more of G5's reach the plant than the cap lets through in half a second (counted,
not timed; how fast the plant steps beside a flood is ``testbed bench flood``'s). The whole
attack over ``testbed up``: tests/system/test_compromised_host.py."""

import threading
import time
from contextlib import ExitStack

import pytest
import zenoh

from fedgrid.testbed.contracts.access import Secrets
from fedgrid.testbed.contracts.protocol import STEP_HZ
from fedgrid.testbed.shells.bus import free_port, key, open_client
from tests.support import wait_for
from tests.system.test_two_routers import accepts, embedded_router

pytestmark = pytest.mark.system

FLOOD_S = 1.0  # s of flood at least
STEPS = 20  # lockstep steps of G6 during the flood, at least
PROBE = b"probe"


def test_a_flood_is_dropped_at_the_router_and_the_others_pass_in_time(tmp_path):
    secrets = Secrets.new("caps", tuple(f"G{i}" for i in range(2, 11)), "G1")
    port = free_port()
    at = f"tcp/127.0.0.1:{port}"
    with ExitStack() as stack:
        embedded_router(stack, secrets, at, tmp_path / "router.log")
        wait_for(lambda: accepts("127.0.0.1", port), 10, "the router")
        plant, g5, g6 = (open_client(at, secrets.credential(who)) for who in ("plant", "agent/G5", "agent/G6"))
        for s in (plant, g5, g6):
            stack.callback(s.close)
        run = secrets.run_id
        got, sent = {"G5": 0, "G6": 0, "behind": []}, {"G5": 0, "G6": 0}
        at_frame = [0]  # G5's received when the plant put the last frame
        pmu = plant.declare_publisher(key(run, "pmu/G6"), congestion_control=zenoh.CongestionControl.BLOCK)
        act = g6.declare_publisher(key(run, "act/G6"), congestion_control=zenoh.CongestionControl.BLOCK)
        flood = g5.declare_publisher(key(run, "act/G5"))
        stop = threading.Event()
        probed = {"G5": threading.Event(), "G6": threading.Event()}  # each path through the router in place

        def on_act(sample):  # the plant: G5's are counted, G6's answered with the next frame (lockstep)
            if sample.payload.to_bytes() == PROBE:
                probed["G5" if str(sample.key_expr).endswith("G5") else "G6"].set()
                return
            if str(sample.key_expr).endswith("G5"):
                got["G5"] += 1
                return
            got["G6"] += 1
            got["behind"].append(got["G5"] - at_frame[0])  # G5's that reached the plant while this step travelled
            if not stop.is_set():
                at_frame[0] = got["G5"]
                pmu.put(b"frame")

        def on_pmu(sample):  # G6: one action per frame (a probe answered with a probe)
            if sample.payload.to_bytes() == PROBE:
                act.put(PROBE)
                return
            sent["G6"] += 1
            act.put(b"action")

        plant.declare_subscriber(key(run, "act/*"), on_act)
        g6.declare_subscriber(key(run, "pmu/G6"), on_pmu)
        # the declarations reached the router: a probe went plant -> G6 -> plant, and one of G5's reached the plant
        def through() -> bool:
            if not probed["G6"].is_set():
                pmu.put(PROBE)
            if not probed["G5"].is_set():
                flood.put(PROBE)
            return all(e.is_set() for e in probed.values())

        wait_for(through, 30, "the probes through the router", interval=0.1)
        t0 = time.monotonic()
        pmu.put(b"frame")
        while time.monotonic() - t0 < FLOOD_S or got["G6"] < STEPS:
            for _ in range(1000):
                flood.put(b"stale")
            sent["G5"] += 1000
        stop.set()
        wait_for(lambda: got["G6"] == sent["G6"], 60, "G6's last action")
        time.sleep(0.5)  # G5's last ones through
        flooded_s = time.monotonic() - t0
    assert got["G6"] == sent["G6"] >= STEPS, (sent, got["G6"])  # every one of G6's arrived, the flood beside each
    assert got["G5"] < sent["G5"], (got["G5"], sent)  # a flood beyond the cap: the router dropped some
    assert 0 < got["G5"] <= STEP_HZ * flooded_s + 1, (got["G5"], sent, flooded_s)  # the cap, over the time it had
    assert max(got["behind"]) <= STEP_HZ * 0.5, sorted(got["behind"])[-5:]  # no step waited behind the flood
