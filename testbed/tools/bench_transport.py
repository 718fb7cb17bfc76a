"""``testbed bench transport``: the testbed's lockstep against bare Zenoh on the same machine.

(a) The floor: one publisher and one responder per agent of the F2 scenario (9 on IEEE 39)
    in separate processes through the same kind of router, one round trip per step: the
    publisher puts one PMU-sized message per generator (10 on IEEE 39), each responder
    answers its own with one action-sized message, the publisher waits for all of them. Two
    more idle client processes stand for the center and the aggregator, so the process count
    is the testbed's (12 + router on IEEE 39). Same payloads, same congestion control
    (BLOCK), same receive path (callback, queue, main thread).
(b) The testbed: ``testbed up`` of F2 with the given deployment, steps per second measured by
    the plant from its first step to its last.
(c) The price of the secure bus: ``testbed up`` of F2 under CPFL with security (the default:
    authenticated users, the router's access control) and with ``--insecure``, run after run
    in the same sitting; the ratio is the median of the paired ratios (goal >= 0.95).
(d) Start-up: from ``up``'s start to the plant's first step, with the roles forked from the
    preloaded fork server (the default) and started from scratch, run after run (paired).
"""

from __future__ import annotations

import os
import queue
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fedgrid.plant.modes import Mode, Source
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.names import PLANT, agent_role
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.runs.orchestrator import up
from fedgrid.testbed.shells.bus import free_port, open_client, port_accepts
from fedgrid.testbed.shells.procutil import die_with_parent, kill, reap, stop


def bench_scenario(deployment: str, steps: int = 100):
    """F2 under ``deployment`` for ``steps`` steps of 0.01 s: what both halves measure."""
    deployment = str(deployment)  # a plain string: the scenario is written as YAML
    return parse_scenario({"name": f"bench_f2_{deployment}", "plant": {"horizon": steps * 0.01},
                           "grid": {"fault": "F2"}, "deployment": {"default": deployment}})


def _pmu(g: str) -> bytes:
    return wire.encode("pmu", PLANT, 1, 100, 1.0, {"gen": g, "delta": 0.123456789, "omega": -0.0123456, "topo": 1})


def _act(g: str) -> bytes:
    return wire.encode("act", agent_role(g), 1, 100, 1.0, {"gen": g, "p_u": 0.0123456789, "source": Source.CPFL})


def responder(endpoint: str, gen: str) -> None:
    import zenoh

    s = open_client(endpoint)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    pub = s.declare_publisher(f"floor/act/{gen}", congestion_control=zenoh.CongestionControl.BLOCK)
    s.declare_subscriber(f"floor/pmu/{gen}", lambda smp: inbox.put(smp.payload.to_bytes()))
    s.declare_subscriber("floor/stop", lambda smp: inbox.put(None))
    payload = _act(gen)
    s.liveliness().declare_token(f"floor/alive/{gen}")
    while True:
        data = inbox.get(timeout=30)
        if data is None:
            break
        wire.decode(data)
        pub.put(payload)
    s.close()


def idle(endpoint: str) -> None:
    s = open_client(endpoint)
    done: queue.SimpleQueue = queue.SimpleQueue()
    s.declare_subscriber("floor/stop", lambda smp: done.put(None))
    done.get(timeout=120)
    s.close()


def floor_steps_per_s(steps: int) -> float:
    """Bare lockstep fan-out, steps per second (starts and stops its own processes)."""
    import zenoh

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "FEDGRID_PARENT_PID": str(os.getpid())}  # each child dies with the bench (die_with_parent)
    procs = [subprocess.Popen([sys.executable, "-m", "fedgrid.testbed.shells.router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, env=env)]
    try:
        while not port_accepts(port):
            time.sleep(0.05)
        sc = bench_scenario(Mode.CPFL)
        gens, agents = sc.generators, sc.agents
        for args in [("responder", g) for g in agents] + [("idle",)] * 2:
            procs.append(subprocess.Popen([sys.executable, "-m", "fedgrid.testbed.tools.bench_transport", args[0],
                                           endpoint, *args[1:]], env=env))
        s = open_client(endpoint)
        alive = set()
        s.liveliness().declare_subscriber("floor/alive/*", lambda smp: alive.add(str(smp.key_expr)), history=True)
        inbox: queue.SimpleQueue = queue.SimpleQueue()
        s.declare_subscriber("floor/act/*", lambda smp: inbox.put(smp.payload.to_bytes()))
        pubs = [s.declare_publisher(f"floor/pmu/{g}", congestion_control=zenoh.CongestionControl.BLOCK) for g in gens]
        payloads = [_pmu(g) for g in gens]
        end = time.monotonic() + 30
        while len(alive) < len(agents) and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.5)
        for step in range(steps + 100):  # 100 warm-up steps
            if step == 100:
                t0 = time.perf_counter()
            for pub, p in zip(pubs, payloads):
                pub.put(p)
            for _ in agents:
                wire.decode(inbox.get(timeout=10))
        rate = steps / (time.perf_counter() - t0)
        s.put("floor/stop", b"")
        time.sleep(0.2)
        s.close()
        return rate
    finally:  # the responders leave on floor/stop; interrupted before it, they are killed after 5 s in all
        deadline = time.monotonic() + 5.0
        for p in procs[1:]:
            if reap(p, max(0.0, deadline - time.monotonic())) is None:
                kill(p)
        stop(procs[0], grace=3.0)


def testbed_run(steps: int, deployment: str, insecure: bool = False, forkserver: bool = True) -> tuple[float, float]:
    """(steps per second, start-up seconds) of ``testbed up`` on F2 under ``deployment``
    (``forkserver`` False: every role process started from scratch)."""

    sc = bench_scenario(deployment, steps)
    with tempfile.TemporaryDirectory() as tmp:
        r = up(sc, Path(tmp) / "run", insecure=insecure, forkserver=forkserver).checked()
    return r.steps_per_s, r.startup_s


def bench_transport(steps: int = 3000, repeats: int = 3) -> dict:
    floor, cpfl, dpfl, startup, insecure, scratch = [], [], [], [], [], []
    for _ in range(repeats):
        floor.append(floor_steps_per_s(steps))
        rate, start = testbed_run(steps, Mode.CPFL)
        cpfl.append(rate)
        startup.append(start)
        scratch.append(testbed_run(steps, Mode.CPFL, forkserver=False)[1])
        insecure.append(testbed_run(steps, Mode.CPFL, insecure=True)[0])
        dpfl.append(testbed_run(steps, Mode.DPFL)[0])
    med = statistics.median
    return {"steps": steps, "repeats": repeats, "floor_steps_per_s": med(floor), "cpfl_steps_per_s": med(cpfl),
            "dpfl_steps_per_s": med(dpfl), "cpfl_ratio": med(cpfl) / med(floor), "dpfl_ratio": med(dpfl) / med(floor),
            "cpfl_insecure_steps_per_s": med(insecure),
            "security_ratio": med(a / b for a, b in zip(cpfl, insecure)),
            "startup_s": med(startup), "startup_scratch_s": med(scratch),
            "startup_ratio": med(a / b for a, b in zip(startup, scratch)),
            "all": {"floor": floor, Mode.CPFL: cpfl, Mode.DPFL: dpfl, "cpfl_insecure": insecure, "startup": startup,
                    "startup_scratch": scratch}}



def results_text(r: dict) -> str:
    """What ``testbed bench transport`` prints of ``bench_transport``'s result (steps/s, seconds)."""
    return "\n".join([
        f"transport, {r['steps']} lockstep steps, median of {r['repeats']} runs:",
        f"  floor (bare Zenoh, 1 publisher + 9 responders, 2 hops): {r['floor_steps_per_s']:.0f} steps/s",
        (f"  testbed up, F2 CPFL (plant -> center -> agent -> plant, 3 hops): {r['cpfl_steps_per_s']:.0f} steps/s"
         f" = {r['cpfl_ratio']:.2f} of the floor"),
        f"  testbed up, F2 DPFL (2 hops): {r['dpfl_steps_per_s']:.0f} steps/s = {r['dpfl_ratio']:.2f} of the floor",
        (f"  secure bus (users, access control) vs --insecure, F2 CPFL: {r['cpfl_steps_per_s']:.0f} vs "
         f"{r['cpfl_insecure_steps_per_s']:.0f} steps/s, paired ratio {r['security_ratio']:.2f} (goal >= 0.95)"),
        (f"  start-up (up's start to the first plant step: router, fork server, 12 processes): {r['startup_s']:.1f} s;"
         f" every process from scratch: {r['startup_scratch_s']:.1f} s (paired ratio {r['startup_ratio']:.2f})"),
    ])

if __name__ == "__main__":
    die_with_parent()  # a bench interrupted while it starts its children loses none (an orphan)
    if sys.argv[1] == "responder":
        responder(sys.argv[2], sys.argv[3])
    elif sys.argv[1] == "idle":
        idle(sys.argv[2])
