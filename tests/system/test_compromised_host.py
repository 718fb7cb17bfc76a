"""A compromised host: agent G5's own credential, taken from a live ``testbed up`` run (F2
under CPFL, lockstep), used to lie on G5's own topic ``act/G5`` while the genuine G5 agent
runs. In turn, keyed on the steps of G5's PMU frames it may read:

1. set-points of 1e6 pu for steps 100..199, then 1.7e308 pu for 200..299, each sent the
   moment G5's frame of that step arrives (racing the genuine agent's action);
2. from step 300, a flood of stale ``act/G5`` messages as fast as one process can put them,
   for 5 s;
3. then 20 maps of 300 000 keys (just under the 4 MiB cap) on ``act/G5``.

The plant saturates the lies to its bound (``plant.limits``) and says so, the state stays
finite and the metrics honest; the router lets at most ``STEP_HZ`` of the flood a second
through (``access.rate_caps``), every other generator's action arrives within its deadline at
every step (the only action timeouts are G5's), the flooder is named in an event, and the maps
are refused by size, unread.
"""

import json
import threading
import time

import msgpack
import numpy as np
import pytest
import zenoh

from fedgrid.plant.limits import setpoint_bound
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.protocol import STEP_HZ
from fedgrid.testbed.contracts.scenario import grid_model, parse_scenario
from fedgrid.testbed.shells.bus import key
from tests.support import processes, session_as, start_up, stopped_at_exit, wait_for, write_scenario

pytestmark = pytest.mark.system

# 45 s of F2 (4500 lockstep steps): long enough that the attack, ~7 s of wall time from the
# first step (3200 steps at 700 steps/s, a fast machine; G5's own actions time out meanwhile),
# lands while the plant steps; 31 s of stepping at 143 steps/s (this machine under a load of 9)
HORIZON_STEPS = 4500
RAW = {"name": "compromised", "plant": {"horizon": HORIZON_STEPS / 100}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}}
LIES = ((100, 200, 1e6), (200, 300, 1.7e308))  # (first step, end step, set-point pu)
FLOOD_FROM, FLOOD_S, MAPS = 300, 5.0, 20


def _act(step: int, p_u: float, seq: int) -> bytes:
    return wire.encode("act", "agent/G5", 10**7 + seq, step, None, {"gen": "G5", "p_u": p_u, "source": "cpfl"})


def _big_map() -> bytes:
    """An ``act`` envelope whose body is a map of 300 000 keys, just under 4 MiB."""
    body = {f"k{i:06d}": i for i in range(300_000)}
    payload = msgpack.packb({"v": wire.VERSION, "kind": "act", "src": "agent/G5", "seq": 1, "step": 1, "t": None,
                             "body": body}, use_bin_type=True)
    assert wire.MAX_BYTES["act"] < len(payload) < wire.MAX_PAYLOAD_BYTES
    return payload


@pytest.fixture(scope="module")
def compromised(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("compromised")
    f = tmp / "compromised.yaml"
    write_scenario(f, RAW)
    out = tmp / "run"
    proc = start_up(f, out)
    sent = {"lies": 0, "flood": 0, "maps": 0, "flood_s": 0.0}
    with stopped_at_exit(proc):
        info = wait_for(lambda: (out / "processes.json").exists() and processes(out), 30, "the run's secrets")
        run_id = info["run_id"]
        g5 = session_as(out, "agent/G5")
        try:
            act = g5.declare_publisher(key(run_id, "act/G5"))
            steps, reached = [], threading.Event()

            def on_pmu(sample):  # G5's frame of step k: lie about step k at once
                k = wire.decode(sample.payload.to_bytes()).step
                steps.append(k)
                for lo, hi, p_u in LIES:
                    if lo <= k < hi:
                        act.put(_act(k, p_u, k))
                        sent["lies"] += 1
                if k >= FLOOD_FROM:
                    reached.set()

            sub = g5.declare_subscriber(key(run_id, "pmu/G5"), on_pmu)
            assert reached.wait(120), f"the plant did not reach step {FLOOD_FROM} (last {steps[-1:]})"
            stale = _act(1, 4.0, 0)
            t0 = time.monotonic()
            while time.monotonic() - t0 < FLOOD_S:  # as fast as this process can put
                for _ in range(1000):
                    act.put(stale)
                sent["flood"] += 1000
            sent["flood_s"] = time.monotonic() - t0
            time.sleep(1.0)  # the flood's backlog drains (the router's and the plant's lane)
            big = _big_map()
            # blocking, so that Zenoh does not drop one under load (its default for a put is to
            # drop when congested: one of the 20 went missing so once): each reaches the plant
            maps = g5.declare_publisher(key(run_id, "act/G5"), congestion_control=zenoh.CongestionControl.BLOCK)
            for _ in range(MAPS):
                maps.put(big)
                sent["maps"] += 1
                time.sleep(0.05)
            sent["last_step"] = steps[-1]
            del sub  # the publisher goes with the session
        finally:
            g5.close()
        _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert sent["last_step"] < HORIZON_STEPS, "the attack ended after the run"
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    return out, events, sent


def test_lies_beyond_the_bound_are_saturated_and_the_state_stays_finite(compromised):
    out, events, sent = compromised
    sat = [e for e in events if e["kind"] == "setpoint_saturated"]
    assert [e["gen"] for e in sat] == ["G5"], sat
    traj = np.load(out / "trajectory.npz")
    bound = setpoint_bound(grid_model(parse_scenario(RAW)).machines.p_mech)
    g5 = list(traj["gens"]).index("G5")
    assert np.abs(traj["p_u"]).max() <= bound
    assert np.isclose(np.abs(traj["p_u"][100:300, g5]).max(), bound)  # some lies won the race, saturated
    assert np.isfinite(traj["omega"]).all() and np.isfinite(traj["delta"]).all()
    assert traj["omega"].shape[0] == HORIZON_STEPS + 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["trajectory_complete"] is True
    # the lies threw G5 out of step: the metrics say so, whatever the rest did
    assert metrics["stabilized"] is False and metrics["synchronous"] is False
    assert metrics["generators"]["G5"]["pole_slips"] > 0
    assert sent["lies"] == 200


def test_a_flood_of_its_own_topic_costs_only_the_flooder(compromised):
    out, events, sent = compromised
    floods = [e for e in events if e["kind"] == "flood"]
    assert floods and {e["peer"] for e in floods} == {"agent/G5"}, floods
    timeouts = [e for e in events if e["kind"] == "action_timeout"]
    assert {e["gen"] for e in timeouts} <= {"G5"}, timeouts  # every other action in time, at every step
    result = json.loads((out / "plant_result.json").read_text())
    # the router let through at most STEP_HZ a second of it: the rest never reached the plant's link
    reached = result["repeated_actions"]["G5"] + result["rejected_wire"].get("flood", 0)
    assert 0 < reached <= STEP_HZ * (sent["flood_s"] + 1.5), (reached, sent)
    assert reached < sent["flood"], (reached, sent)  # the flood was one: the router dropped part of it


def test_maps_of_300000_keys_are_refused_by_size(compromised):
    out, _, sent = compromised
    result = json.loads((out / "plant_result.json").read_text())
    assert result["rejected_wire"].get("oversize", 0) == sent["maps"]
    log = (out / "logs" / "plant.log").read_text()
    assert "oversize" in log and "handler error" not in log
