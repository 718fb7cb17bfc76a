"""A compromised agent floods the topics it may write, with agent G5's own credential taken
from a live ``testbed up`` run while the genuine G5 runs (security on, real processes):

1. its telemetry (``telemetry/agent/G5``, 2000-entry stats maps, as fast as one process can
   put them) during a lockstep F2 CPFL run: the issue's attack, which before the caps slowed
   the plant 2.5x, made centre commands miss their deadline and moved the trajectory;
2. its FL update (``fl/update/G5``, 3 MB updates of a round that never comes) during the
   training of ``short_training()``.

The router lets at most ``max_hz`` a second of each through (``access.rate_caps``), the
receivers' gate holds the rest (``shells.inbox.RateGate``), and the honest senders pace
themselves (``shells.pacing``) so that none of theirs is dropped: nobody is called hung, every
round completes with every client, nobody falls back, and the run is bit for bit the clean
one (the lockstep: the same scenario under ``testbed run``; the training: the suite's shared
model, ``small_model``, trained by ``testbed run`` from the same scenario).

The flood's premises are counts, not rates: it ran beside the run (a second's worth of the cap
got through; every round was trained under it) and beyond the cap (at least five times what
got through was put). The caps' ceilings are the one use of the test's clock: over a window
that encloses every message counted (from before the first put to after the last count), the
router lets through at most one per ``1 / max_hz`` s and a link, however slow the machine.
"""

import json
import threading
import time

import numpy as np
import pytest

from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.protocol import MODEL_HZ, TELEMETRY_HZ
from fedgrid.testbed.shells.bus import key
from tests.support import processes, run_cli, session_as, start_up, stopped_at_exit, wait_for, write_scenario

pytestmark = pytest.mark.system

RAW = {"name": "telemetry_flood", "plant": {"horizon": 10.0}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}}
TRAJECTORY = ("delta", "omega", "p_u", "source")


def _events(out):
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


def _same_trajectory(a, b) -> None:
    with np.load(a / "trajectory.npz") as x, np.load(b / "trajectory.npz") as y:
        for name in TRAJECTORY:
            assert np.array_equal(x[name], y[name]), name


def _no_one_hung_or_fell_back(out) -> None:
    events = _events(out)
    kinds = {e["kind"] for e in events}
    assert not kinds & {"process_hung", "process_restarted", "phase_restarted", "action_timeout"}, kinds
    outcome = json.loads((out / "outcome.json").read_text())
    assert outcome.get("hung", []) == [], outcome
    fallbacks = json.loads((out / "metrics.json").read_text())["communication"]["fallbacks"]
    assert not any(fallbacks.values()), fallbacks


class Flood:
    """Puts ``payload`` on ``topic`` of the run in ``out`` as G5, as fast as one thread can,
    from when ``start`` holds until ``stop`` does (or the run ends); counts what it sent and
    what a monitor session (with the read-only credential) received of ``heard`` meanwhile: of
    the flood's own (``heard``, its payload) and the rest (``others``, the genuine G5's).
    ``seconds``: from before its first put to when it saw ``stop``; ``window``: to after the
    last count (``seconds`` and the drain)."""

    def __init__(self, out, topic: str, payload: bytes, start, stop, heard: str | None = None):
        self.out, self.topic, self.payload, self.start, self.stop = out, topic, payload, start, stop
        self.sent, self.seconds, self.window, self.heard, self.others = 0, 0.0, 0.0, 0, 0
        self.heard_topic = heard
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.error = None

    def _run(self):
        try:
            run_id = processes(self.out)["run_id"]
            with session_as(self.out, "agent/G5") as g5, session_as(self.out, "monitor") as monitor:
                if self.heard_topic:
                    monitor.declare_subscriber(key(run_id, self.heard_topic), self._heard)
                pub = g5.declare_publisher(key(run_id, self.topic))
                while not self.start():
                    time.sleep(0.05)
                t0 = time.monotonic()
                while not self.stop():
                    for _ in range(50):
                        pub.put(self.payload)
                    self.sent += 50
                self.seconds = time.monotonic() - t0
                time.sleep(0.5)  # what the router let through reaches the monitor (the count ends after it)
                self.window = time.monotonic() - t0
        except Exception as exc:  # noqa: BLE001 (reported by the test)
            self.error = exc

    def _heard(self, sample):
        if sample.payload.to_bytes() == self.payload:
            self.heard += 1
        else:
            self.others += 1


def _telemetry_map() -> bytes:
    stats = {f"s{i:04d}": float(i) for i in range(2000)}
    return wire.encode("telemetry", "agent/G5", 10**9, None, None, {"role": "agent/G5", "stats": stats})


def _plant_stepping(out):
    telemetry = out / "logs" / "plant.log"
    return telemetry.exists() and "started stepping" in telemetry.read_text()


@pytest.fixture(scope="module")
def clean_lockstep(tmp_path_factory):
    """The run without an attacker: the same scenario in one process (``up == run``)."""
    tmp = tmp_path_factory.mktemp("clean")
    f = write_scenario(tmp / "telemetry_flood.yaml", RAW)
    r = run_cli("run", str(f), "--out", str(tmp / "run"))
    assert r.returncode == 0, r.stderr
    return f, tmp / "run"


def test_a_telemetry_flood_costs_the_others_nothing(clean_lockstep, tmp_path):
    f, clean = clean_lockstep
    out = tmp_path / "run"
    proc = start_up(f, out)
    with stopped_at_exit(proc):
        wait_for(lambda: (out / "processes.json").exists() and processes(out), 60, "the run's secrets")
        flood = Flood(out, "telemetry/agent/G5", _telemetry_map(), start=lambda: _plant_stepping(out),
                      stop=lambda: proc.poll() is not None, heard="telemetry/agent/G5")
        flood.thread.start()
        _, stderr = proc.communicate(timeout=240)
        flood.thread.join(30)
    assert proc.returncode == 0, stderr
    assert flood.error is None, flood.error
    counts = (flood.sent, flood.heard, flood.others, flood.window)
    assert flood.heard >= TELEMETRY_HZ, counts  # it ran beside the run: a second's worth of the cap got through
    assert flood.sent >= 5 * flood.heard, counts  # a flood beyond the cap: at least 5 times what passed was put
    # the router let through at most its cap of the flood's session over the window (a ceiling that holds on any
    # machine: every pass counted happened in it); the genuine G5's came beside it
    assert flood.heard <= TELEMETRY_HZ * flood.window + 1 and flood.others > 0, counts
    _no_one_hung_or_fell_back(out)
    _same_trajectory(clean, out)


def _update(arrays: int = 1, elements: int = 400_000) -> bytes:
    """A well-formed fl_update of G5 for a round that never comes (rejected by the rounds), 3.2 MB."""
    params = {f"w{i}": np.zeros(elements, dtype=np.float64) for i in range(arrays)}
    body = {"gen": "G5", "round": 10**6, "params": params, "n_samples": 1, "loss": 0.0}
    payload = wire.encode("fl_update", "agent/G5", 10**9, 1, None, body)
    assert len(payload) < wire.MAX_BYTES["fl_update"]
    return payload


def _phase(out, run_id: str, phases: list, session) -> None:
    def on(sample):
        try:
            phases.append(wire.decode(sample.payload.to_bytes()).body["stats"].get("phase"))
        except wire.DecodeError:
            pass
    return session.declare_subscriber(key(run_id, "telemetry/orchestrator"), on)


def test_an_update_flood_during_training_costs_the_others_nothing(small_model, tmp_path):
    out = tmp_path / "run"  # a cold cache: the run trains
    proc = start_up(small_model.scenario, out)
    with stopped_at_exit(proc):
        info = wait_for(lambda: (out / "processes.json").exists() and processes(out), 60, "the run's secrets")
        phases: list = []
        rounds_file, rounds_at = out / "fl_rounds.jsonl", {}

        def rounds_done(when):  # the rounds the run had completed when the flood started and stopped
            rounds_at[when] = len(rounds_file.read_text().splitlines()) if rounds_file.exists() else 0
            return True

        with session_as(out, "monitor") as monitor:
            sub = _phase(out, info["run_id"], phases, monitor)
            flood = Flood(out, "fl/update/G5", _update(), start=lambda: "train" in phases[-1:] and rounds_done("start"),
                          stop=lambda: (proc.poll() is not None or (phases and phases[-1] != "train"))
                          and rounds_done("stop"))
            flood.thread.start()
            _, stderr = proc.communicate(timeout=300)
            flood.thread.join(30)
            sub.undeclare()
    assert proc.returncode == 0, stderr
    assert flood.error is None, (flood.error, phases[-3:])
    rounds = [json.loads(line) for line in (out / "fl_rounds.jsonl").read_text().splitlines()]
    clean_rounds = [json.loads(line) for line in (small_model.run / "fl_rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rounds] == [r["round"] for r in clean_rounds]
    assert all(r["participants"] == c["participants"] for r, c in zip(rounds, clean_rounds)), rounds  # G5 too
    # it ran beside the training: a round at least was completed while it flooded, and it flooded to the last
    assert rounds_at["start"] < rounds_at["stop"] == len(rounds), (rounds_at, phases[-3:])
    telemetry = json.loads((out / "telemetry.json").read_text())
    agg = next(v for k, v in telemetry.items() if k.endswith("aggregator") and k.startswith("train"))
    received = agg.get("recv:fl/update/G5", 0)
    assert flood.sent >= 5 * received, (flood.sent, agg)  # a flood beyond the cap: at least 5 times what got in
    # the aggregator decoded at most the cap of the flood (the router's, then its own gate's) over its span, which
    # encloses every receipt (the training's processes are stopped before the orchestrator says the next phase),
    # and the genuine G5's (one a round and broadcast attempt: two a round at most)
    assert received <= MODEL_HZ * flood.seconds + 1 + 2 * len(rounds), (received, flood.seconds, agg)
    with np.load(out / "model.npz") as a, np.load(small_model.run / "model.npz") as b:
        assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    _no_one_hung_or_fell_back(out)
    _same_trajectory(small_model.run, out)
