"""``testbed monitor [--connect ENDPOINT] [--run RUN_ID]``: a live, read-only view of a run.

It attaches to the run's Zenoh key space (from any terminal, while ``testbed up`` runs) and
only listens: the processes' telemetry (``telemetry/<role>``, published with congestion
control DROP, twice a second), the run's events (``events``, from the plant and the
orchestrator) and the liveliness tokens (``alive/<role>``). Subscriber callbacks only queue
what arrives; the screen is redrawn four times a second from the latest state, so a slow
terminal loses frames, never slows the plant.

The view (``render``, a pure function of the state and the clock it is given): the phase
(data collection, round r of R, execution), simulated time and speed against real time; per
generator its control source (CPFL, NN, DPFL, none, missing; ``offline`` when its agent's
token is gone), omega (rad/s), delta - delta* (rad), P_u (pu), its WAN link (ok, degraded,
down) and a trend of omega, every row on one scale (symmetric around 0 at the largest
|omega| of the trend window over all rows, shown in the column's header); the FL panel
(round, participants, weights, loss); the last events. Until the first telemetry it says it
is waiting for the run (its id and endpoint); once ``SILENT_S`` pass without telemetry from
any process it says the run has ended or died, with the phase, simulated time and wall clock
of what it heard last, and it goes back to the live view if telemetry comes again (a restarted
process, a slow machine). ``q`` or Ctrl-C leaves (the terminal is restored); it also leaves on
its own a moment after the run ends (its plant's ``end`` event, or its plant's token gone
after it reported ``done``); a run that died stays on the screen, said so, until ``q``.
``testbed up`` shows the same view under its progress bars when stdout is a terminal (and
tells it the scenario's generators); attached from elsewhere, the view takes the generators
from the plant's telemetry (its ``w:<Gi>`` entries, in the case's order, and ``reference``).
"""

from __future__ import annotations

import math
import os
import queue
import select
import sys
import termios
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from fedgrid.plant.modes import Source
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.access import READ_ONLY, SECRETS_FILE, Credential, load_secrets
from fedgrid.testbed.contracts.names import AGGREGATOR, ORCHESTRATOR, PLANT, Phase, agent_role
from fedgrid.testbed.contracts.rundir import PROCESSES_FILE, read_processes
from fedgrid.testbed.shells.bus import Tls, key, open_client

TREND = 40  # omega samples per generator in the trend (telemetry at 2 Hz)
SPARK = "▁▂▃▄▅▆▇█"
SOURCE_LABEL = {s: s.upper() if s in (Source.CPFL, Source.NN, Source.DPFL) else str(s) for s in Source}  # the laws in capitals
PHASE_LABEL = {Phase.COLLECT: "data collection", Phase.TRAIN: "federated training", Phase.EXECUTE: "execution"}
END_LINGER_S = 1.5
SILENT_S = 4.0  # wall s without telemetry (sent every 0.5 s) before the view says the run is gone; + a frame: within 5 s
TEXT_KEYS = ("strategy", "excluded", "state", "phase", "reference")  # telemetry values the view reads as text (and src:<gen>, wan:<gen>)
MAX_GENERATORS = 64  # learned from telemetry: a foreign publisher cannot grow the table without bound


def readable(stats: dict) -> dict:
    """The telemetry entries the view can use: text where it reads text, finite numbers
    elsewhere; anything else (a foreign or broken publisher) is left out, never drawn."""
    out = {}
    for k, v in stats.items():
        if k in TEXT_KEYS or k.startswith(("src:", "wan:")):
            if isinstance(v, str):
                out[k] = v[:60 if k == "excluded" else 20]
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[k] = v
    return out


@dataclass
class MonitorState:
    """What the view shows, updated from telemetry, events and liveliness (no I/O). The
    ``at`` of the updates is the wall clock (s since the epoch, ``time.time()`` if not given):
    the view shows the last telemetry's time of day and measures the silence since then (one
    clock for both: a step of the system clock reads as a moment's silence, or none)."""

    run_id: str = ""
    endpoint: str = ""  # the router the view listens to ("" under testbed up: its own)
    generators: tuple[str, ...] = ()  # the rows, in the case's order; () = learn them from the plant's telemetry
    reference: str | None = None  # the machine the plant drives (no agent); None = from the plant's telemetry
    phase: str | None = None  # None until the orchestrator's telemetry or a phase event says it
    plant: dict = field(default_factory=dict)
    aggregator: dict = field(default_factory=dict)
    alive: set[str] = field(default_factory=set)
    trend: dict[str, deque] = field(default_factory=dict)
    events: deque = field(default_factory=lambda: deque(maxlen=8))
    heard_at: float | None = None  # wall s of the last telemetry of any process; None: none yet
    ended_at: float | None = None  # wall s when the run's end was seen
    _speed_ref: tuple[float, float] | None = None  # (wall s, sim s) at the first stepping telemetry

    def __post_init__(self):
        self._learn = (not self.generators, self.reference is None)
        self.generators = tuple(self.generators)
        self.trend = {g: deque(maxlen=TREND) for g in self.generators}

    def _learn_generators(self, stats: dict) -> None:
        if self._learn[0]:
            new = [k[2:] for k in stats if k.startswith("w:") and k[2:] not in self.trend and len(k) <= 22]
            self.generators += tuple(new[:max(0, MAX_GENERATORS - len(self.generators))])
            for g in self.generators:
                self.trend.setdefault(g, deque(maxlen=TREND))
        if self._learn[1] and "reference" in stats:
            self.reference = stats["reference"]

    def on_telemetry(self, role: str, stats: dict, at: float | None = None) -> None:
        self.heard_at = time.time() if at is None else at
        stats = readable(stats)
        if role == PLANT:
            self.plant = stats
            self._learn_generators(stats)
            if stats.get("state") == "stepping" and self._speed_ref is None:
                self._speed_ref = (stats.get("wall_time", 0.0), stats.get("t", 0.0))
            for g in self.generators:
                if f"w:{g}" in stats:
                    self.trend[g].append(stats[f"w:{g}"])
        elif role == AGGREGATOR:
            self.aggregator = stats
        elif role == ORCHESTRATOR and stats.get("phase", self.phase) != self.phase:
            self.on_event("phase", stats["phase"], None)

    def on_event(self, kind: str, what: str, t: float | None, at: float | None = None) -> None:
        if kind == "phase":
            self.phase = what
            self.plant, self._speed_ref = {}, None
            for g in self.generators:
                self.trend[g].clear()
            return
        when = f"t = {t:7.2f} s" if t is not None else " " * 11
        self.events.append(f"{when}  {kind}: {what}")
        if kind == "end" and self.phase == Phase.EXECUTE:
            self.ended_at = time.time() if at is None else at

    def on_alive(self, role: str, alive: bool, at: float | None = None) -> None:
        (self.alive.add if alive else self.alive.discard)(role)
        if role == PLANT and not alive and self.phase == Phase.EXECUTE and self.plant.get("state") == "done" \
                and self.ended_at is None:  # its end event lost; a plant gone mid-run is a death, not the end
            self.ended_at = time.time() if at is None else at

    def speed(self) -> float | None:
        """Simulated seconds per wall second since stepping began."""
        s, ref = self.plant, self._speed_ref
        if ref is None or "t" not in s or s.get("wall_time", 0.0) <= ref[0]:
            return None
        return (s["t"] - ref[1]) / (s["wall_time"] - ref[0])

    def source(self, gen: str) -> str:
        """The generator's control source; ``offline`` while its agent is gone mid-run (at
        the end, when every agent has left, the last source stays shown)."""
        if gen != self.reference and self.phase == Phase.EXECUTE and agent_role(gen) not in self.alive \
                and self.plant.get("state") != "done":
            return "offline"
        return SOURCE_LABEL.get(self.plant.get(f"src:{gen}"), "-")


    def silence(self, now: float) -> str | None:
        """What the view says instead of pretending the run is live (``now``: wall s), or None
        while telemetry comes: waiting for the first, or the run gone quiet for ``SILENT_S``."""
        if self.heard_at is None:
            return f"waiting for run {self.run_id}" + (f" at {self.endpoint}" if self.endpoint else "") + \
                ": no telemetry yet"
        quiet = now - self.heard_at
        if quiet < SILENT_S:
            return None
        seen = "last seen" + (f" phase {PHASE_LABEL.get(self.phase, self.phase)}" if self.phase else "")
        if "t" in self.plant:
            seen += f" at t = {self.plant['t']:.2f} s"
        return f"no telemetry for {quiet:.0f} s: the run has ended or died; {seen} " \
               f"({time.strftime('%H:%M:%S', time.localtime(self.heard_at))})"


def sparkline(values, scale: float) -> str:
    """One bar per value on the shared scale: -scale the lowest, 0 the middle, +scale the
    highest (values beyond it clipped); all middle when ``scale`` is 0."""
    top = len(SPARK) - 1
    return "".join(SPARK[max(0, min(top, int((v / (scale or 1.0) + 1.0) / 2.0 * top + 0.5)))] for v in values)


def render(state: MonitorState, now: float, hint: str = "q or Ctrl-C: leave (the run goes on)"):
    """The view of ``state`` at wall clock ``now`` (s since the epoch) as a rich renderable,
    with ``hint`` (the keys) at the bottom."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    p, a = dict(state.plant), dict(state.aggregator)
    head = f"fedgrid run {state.run_id}"
    if state.phase:
        head += f"   phase: {PHASE_LABEL.get(state.phase, state.phase)}"
    if state.phase == Phase.TRAIN and a.get("rounds"):
        head += f", round {min(a.get('round', 0) + 1, a['rounds'])} of {a['rounds']} ({a.get('round', 0)} done)"
    if p.get("horizon"):
        head += f"   t = {p.get('t', 0.0):.2f} / {p['horizon']:g} s ({p.get('state', '?')})"
        speed = state.speed()
        if speed:
            head += f", {speed:.2f}x real time"
    trends = {g: list(state.trend.get(g, ())) for g in state.generators}  # copies: Zenoh threads append meanwhile
    scale = max((abs(v) for vals in trends.values() for v in vals), default=None)
    trend_col = "omega trend" if scale is None else f"omega trend (±{scale:.2g} rad/s)"
    gens = Table(box=None, pad_edge=False, header_style="bold")
    for col in ("gen", "control", "omega rad/s", "delta-delta* rad", "P_u pu", "link", "alive", trend_col):
        gens.add_column(col, justify="right" if col not in ("gen", "control", "link", "alive", trend_col) else "left")
    for g in state.generators:
        name = PLANT if g == state.reference else agent_role(g)
        w, dev, pu = p.get(f"w:{g}"), p.get(f"dev:{g}"), p.get(f"pu:{g}")
        gens.add_row(g, state.source(g), "-" if w is None else f"{w:+.4f}", "-" if dev is None else f"{dev:+.3f}",
                     "-" if pu is None else f"{pu:+.3f}", p.get(f"wan:{g}", "-"),
                     "yes" if name in state.alive else "no", sparkline(trends[g], scale or 0.0))
    parts = [Text(head, style="bold")]
    quiet = state.silence(now)
    if quiet is not None:
        parts.append(Text(quiet, style="bold yellow" if state.heard_at is None else "bold red"))
    parts.append(gens)
    if a.get("phase") == Phase.TRAIN or state.phase == Phase.TRAIN:
        weights = " ".join(f"{k[7:]} {v:.3f}" for k, v in sorted(a.items()) if k.startswith("weight:"))
        loss = a.get("last_loss")
        parts.append(Text(f"FL: round {a.get('round', 0)} / {a.get('rounds', '?')} done, participants "
                          f"{a.get('participants', '-')}, updates in {a.get('updates_in', 0)}, mean local loss "
                          f"{'-' if loss is None else f'{loss:.3e}'}" + (f"\n    weights: {weights}" if weights else "")))
        if a.get("excluded"):  # a robust rule left a client out of the last round: flagged
            parts.append(Text(f"    flagged (excluded by {a.get('strategy', 'the strategy')} in round {a.get('round')}): "
                              f"{a['excluded']}", style="bold red"))
    events = list(state.events)  # one copy: under testbed up, Zenoh threads append while this draws
    parts.append(Text("events:\n" + ("\n".join(f"  {e}" for e in events) or "  (none yet)")))
    parts.append(Text(hint, style="dim"))
    return Group(*parts)


class FoundRun(NamedTuple):
    endpoint: str
    run_id: str
    credential: Credential | None  # the run's read-only monitor credential; None on an insecure bus


def find_run(logs: Path, run_id: str | None) -> FoundRun:
    """The run's endpoint, id and monitor credential, from the ``processes.json`` and
    ``secrets.json`` of its directory (the newest live run without an id). A secure run's
    secrets file is readable by its owner only: whoever may read it may watch the run."""
    candidates = sorted(list(logs.glob(f"*/{PROCESSES_FILE}")) + list(logs.glob(f"experiments/*/*/{PROCESSES_FILE}")),
                        key=lambda p: p.stat().st_mtime, reverse=True)
    for path in candidates:
        info = read_processes(path.parent)
        if info is None:
            continue
        if (run_id is not None and info.get("run_id") == run_id) or (run_id is None and _alive(info.get(ORCHESTRATOR))):
            credential = None
            if info.get("secure", False):
                credential = load_secrets(path.parent / SECRETS_FILE).credential(READ_ONLY)
            return FoundRun(info["endpoint"], info["run_id"], credential)
    raise LookupError(f"no {'run ' + run_id if run_id else 'running testbed'} under {logs} (give --run and --connect)")


def _alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
        return True
    except (OSError, TypeError, ValueError):
        return False


def run_monitor(endpoint: str, run_id: str, stream=sys.stdout, credential: Credential | None = None,
                tls: Tls | None = None) -> int:
    """Attach (as the read-only ``monitor`` user on a secure bus), draw until q / Ctrl-C / the
    end of the run; returns the exit code (0)."""
    from rich.console import Console
    from rich.live import Live

    inbox: queue.SimpleQueue = queue.SimpleQueue()
    state = MonitorState(run_id, endpoint)
    session = open_client(endpoint, credential, tls)
    prefix = key(run_id, "")

    def on_sample(sample):
        inbox.put(("data", str(sample.key_expr), sample.payload.to_bytes()))

    def on_alive(sample):
        import zenoh

        inbox.put(("alive", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    subs = [session.declare_subscriber(key(run_id, "telemetry/**"), on_sample),
            session.declare_subscriber(key(run_id, "events"), on_sample),
            session.liveliness().declare_subscriber(key(run_id, "alive/**"), on_alive, history=True)]
    keys = _Keys(sys.stdin)
    try:
        with keys, Live(render(state, time.time()), console=Console(file=stream), refresh_per_second=4, transient=False) as live:
            while True:
                for _ in range(1000):  # at most this many per frame: the rest waits, nothing blocks
                    try:
                        what, k, data = inbox.get_nowait()
                    except queue.Empty:
                        break
                    topic = k.removeprefix(prefix)
                    if what == "alive":
                        state.on_alive(topic[len("alive/"):], data)
                        continue
                    try:
                        msg = wire.decode(data, frozenset({"telemetry", "event"}))
                    except wire.DecodeError:
                        continue
                    if msg.kind == "telemetry":
                        state.on_telemetry(msg.body["role"], msg.body["stats"])
                    else:
                        state.on_event(msg.body["kind"], msg.body["what"], msg.t)
                now = time.time()
                live.update(render(state, now))
                if keys.pressed("q") or (state.ended_at is not None and now - state.ended_at > END_LINGER_S):
                    break
                time.sleep(0.25)
    except KeyboardInterrupt:
        pass
    finally:
        del subs
        session.close()
    return 0


class _Keys:
    """Single key presses from a terminal (cbreak mode, restored on exit); nothing otherwise."""

    def __init__(self, stream):
        self.stream = stream
        self.saved = None

    def __enter__(self):
        try:
            fd = self.stream.fileno()
            if os.isatty(fd):
                self.saved = termios.tcgetattr(fd)
                tty.setcbreak(fd)
        except (ImportError, OSError, ValueError):
            self.saved = None
        return self

    def __exit__(self, *exc):
        if self.saved is not None:
            termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self.saved)
        return False

    def pressed(self, char: str) -> bool:
        if self.saved is None:
            return False

        fd = self.stream.fileno()
        while select.select([fd], [], [], 0)[0]:
            if os.read(fd, 1).decode(errors="ignore").lower() == char:
                return True
        return False
