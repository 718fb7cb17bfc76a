"""``testbed bench flood``: what a flooding agent costs an honest one, with and without the
router's rate caps (``access.rate_caps``), on the same machine in one sitting.

Each arm: a router with the run's users and access control (``testbed router-config``'s
form), with or without the caps; a plant session here and agent G6 in its own process play
lockstep (a frame on ``pmu/G6``, G6's action on ``act/G6``, the next frame) for
``seconds`` s, while agent G5, in a third process with its own credential, puts stale
actions on ``act/G5`` as fast as it can; ``hogs`` busy processes beside it stand for a
loaded machine. Reported per arm: G6's round trips (count, median and largest, s) during
the flood, the flood's rate at its sender and how much of it reached the plant. The arms
alternate ``repeats`` times; the ratio is the median of the paired ratios of the largest
round trip (without caps / with).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from fedgrid.testbed.contracts.access import Secrets, access_control, credential_file, rate_caps, write_private
from fedgrid.testbed.shells.bus import config_dict, free_port, key, open_client, port_accepts
from fedgrid.testbed.shells.procutil import kill, stop

AGENTS = tuple(f"G{i}" for i in range(2, 11))  # IEEE 39's

# agent G5: argv endpoint credential-file key seconds; prints the messages it put
FLOODER = """
import sys, time
from fedgrid.testbed.contracts.access import load_credential
from fedgrid.testbed.shells.bus import open_client
at, cred, topic, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
with open_client(at, load_credential(cred)) as s:
    pub = s.declare_publisher(topic)
    sys.stdin.readline()
    n, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        for _ in range(1000):
            pub.put(b"stale")
        n += 1000
    print(n, time.monotonic() - t0, flush=True)
"""

# agent G6: one action per frame, until its stdin closes
RESPONDER = """
import sys, zenoh
from fedgrid.testbed.contracts.access import load_credential
from fedgrid.testbed.shells.bus import open_client
at, cred, frames, acts = sys.argv[1:5]
with open_client(at, load_credential(cred)) as s:
    pub = s.declare_publisher(acts, congestion_control=zenoh.CongestionControl.BLOCK)
    sub = s.declare_subscriber(frames, lambda sample: pub.put(sample.payload.to_bytes()))
    print("ready", flush=True)
    sys.stdin.read()
"""


def _router(folder: Path, secrets: Secrets, caps: bool) -> tuple[subprocess.Popen, str]:
    port = free_port()
    at = f"tcp/127.0.0.1:{port}"
    users = write_private(folder / "users.txt", secrets.users_dictionary())
    conf = config_dict("router", listen=at, users_file=str(users), acl=access_control(secrets),
                       downsampling=rate_caps(secrets) if caps else None)
    path = write_private(folder / "zenohd.json5", json.dumps(conf))
    proc = subprocess.Popen([sys.executable, "-m", "fedgrid.testbed.shells.router", "--config", str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 20
    while not port_accepts(port):
        if time.monotonic() > end or proc.poll() is not None:
            kill(proc)
            raise RuntimeError("the bench's router did not start")
        time.sleep(0.05)
    return proc, at


def _arm(caps: bool, seconds: float) -> dict:
    secrets = Secrets.new("flood", AGENTS, "G1")
    run = secrets.run_id
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory(prefix="fedgrid-bench-flood-") as tmp:
        folder = Path(tmp)
        creds = {u: write_private(folder / credential_file(u), secrets.credential(u).to_json())
                 for u in ("agent/G5", "agent/G6")}
        router, at = _router(folder, secrets, caps)
        procs.append(router)
        try:
            g6 = subprocess.Popen([sys.executable, "-c", RESPONDER, at, str(creds["agent/G6"]), key(run, "pmu/G6"),
                                   key(run, "act/G6")], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            procs.append(g6)
            g5 = subprocess.Popen([sys.executable, "-c", FLOODER, at, str(creds["agent/G5"]), key(run, "act/G5"),
                                   str(seconds)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            procs.append(g5)
            g6.stdout.readline()
            return _lockstep(at, secrets, g5, seconds)
        finally:
            for p in reversed(procs):
                if p.stdin:
                    p.stdin.close()
                stop(p, grace=5.0)


def _lockstep(at: str, secrets: Secrets, g5: subprocess.Popen, seconds: float) -> dict:
    """The plant's side of one arm: G6's round trips while G5 floods (started here)."""
    import zenoh

    run = secrets.run_id
    trips: list[float] = []
    reached = {"G5": 0}
    sent_at = [0.0]
    answered = threading.Event()
    with open_client(at, secrets.credential("plant")) as plant:
        frames = plant.declare_publisher(key(run, "pmu/G6"), congestion_control=zenoh.CongestionControl.BLOCK)

        def on_act(sample):
            if str(sample.key_expr).endswith("/G5"):
                reached["G5"] += 1
            else:
                trips.append(time.monotonic() - sent_at[0])
                answered.set()

        sub = plant.declare_subscriber(key(run, "act/*"), on_act)
        time.sleep(0.5)  # the declarations reach the router
        g5.stdin.write("go\n")
        g5.stdin.flush()
        end = time.monotonic() + seconds
        lost = 0
        while time.monotonic() < end:
            answered.clear()
            sent_at[0] = time.monotonic()
            frames.put(b"frame")
            if not answered.wait(5.0):
                lost += 1  # an action that never came (a flood without caps may lose one)
        flood = g5.stdout.readline().split()
        sub.undeclare()
    n, flood_s = (int(flood[0]), float(flood[1])) if len(flood) == 2 else (0, seconds)
    return {"round_trips": len(trips), "median_s": statistics.median(trips) if trips else None,
            "max_s": max(trips) if trips else None, "lost": lost, "flood_per_s": n / flood_s,
            "reached_per_s": reached["G5"] / flood_s}


def bench_flood(seconds: float = 5.0, repeats: int = 3, hogs: int = 0) -> dict:
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(hogs)]
    try:
        arms = {"without caps": [], "with caps": []}
        for _ in range(repeats):
            arms["without caps"].append(_arm(False, seconds))
            arms["with caps"].append(_arm(True, seconds))
    finally:
        for b in busy:
            kill(b)
    ratios = [a["max_s"] / b["max_s"] for a, b in zip(arms["without caps"], arms["with caps"])
              if a["max_s"] and b["max_s"]]
    return {"seconds": seconds, "repeats": repeats, "hogs": hogs, "arms": arms,
            "max_ratio": statistics.median(ratios) if ratios else None}


def results_text(r: dict) -> str:
    lines = [f"bench flood: {r['repeats']} pairs of {r['seconds']:g} s, {r['hogs']} busy processes beside",
             f"{'arm':<14}{'round trips':>12}{'median ms':>11}{'max ms':>9}{'lost':>6}{'flood/s':>10}{'reached/s':>11}"]
    for name, runs in r["arms"].items():
        for a in runs:
            med = f"{1e3 * a['median_s']:.2f}" if a["median_s"] is not None else "-"
            mx = f"{1e3 * a['max_s']:.1f}" if a["max_s"] is not None else "-"
            lines.append(f"{name:<14}{a['round_trips']:>12}{med:>11}{mx:>9}{a['lost']:>6}"
                         f"{a['flood_per_s']:>10.0f}{a['reached_per_s']:>11.0f}")
    if r["max_ratio"] is not None:
        lines.append(f"largest round trip, without caps / with (median of the pairs): {r['max_ratio']:.1f}x")
    return "\n".join(lines)
