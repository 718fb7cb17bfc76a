"""``testbed monitor [--connect ENDPOINT] [--run RUN_ID]``: a live, read-only view of a run.

It attaches to the run's Zenoh key space (from any terminal, while ``testbed up`` runs) and
only listens: the processes' telemetry (``telemetry/<role>``, published with congestion
control DROP, twice a second), the run's events (``events/<sender>``, from the plant, the
aggregator and the orchestrator) and the liveliness tokens (``alive/<role>``). Subscriber callbacks only queue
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
after it reported ``done``; attached late, before the orchestrator's telemetry said the
phase, an ``end`` counts once it says execution, and what was heard meanwhile is kept); a run
that died stays on the screen, said so, until ``q``. The layout fits the console (``layout``):
every generator's row when they fit, else the most disturbed ones and a line for the rest.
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
from fedgrid.testbed.contracts.protocol import EVENT_TOPICS, sender_ok
from fedgrid.testbed.contracts.rundir import PROCESSES_FILE, read_processes
from fedgrid.testbed.runs.run_metrics import generator_runs
from fedgrid.testbed.shells.bus import Tls, key, open_client
from fedgrid.testbed.shells.inbox import RateGate

TREND = 40  # omega samples per generator in the trend (telemetry at 2 Hz)
SPARK = "▁▂▃▄▅▆▇█"
SOURCE_LABEL = {s: s.upper() if s in (Source.CPFL, Source.NN, Source.DPFL) else str(s) for s in Source}  # the laws in capitals
PHASE_LABEL = {Phase.COLLECT: "data collection", Phase.TRAIN: "federated training", Phase.EXECUTE: "execution"}
END_LINGER_S = 1.5
SILENT_S = 4.0  # wall s without telemetry (sent every 0.5 s) before the view says the run is gone; + a frame: within 5 s
TEXT_KEYS = ("strategy", "excluded", "state", "phase", "reference")  # telemetry values the view reads as text (and src:<gen>, wan:<gen>)
EXCLUDED_CHARS = 240  # of the aggregator's excluded clients (", "-separated): 40 or more names of an NPCC federation
MAX_GENERATORS = 64  # learned from telemetry: a foreign publisher cannot grow the table without bound


def readable(stats: dict) -> dict:
    """The telemetry entries the view can use: text where it reads text, finite numbers
    elsewhere; anything else (a foreign or broken publisher) is left out, never drawn."""
    out = {}
    for k, v in stats.items():
        if k in TEXT_KEYS or k.startswith(("src:", "wan:")):
            if isinstance(v, str):
                out[k] = v[:EXCLUDED_CHARS if k == "excluded" else 20]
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
    _end_unplaced: float | None = None  # wall s of an end event heard before the phase was known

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
            if self.phase is None:  # attached mid-phase: what was heard so far is of this phase, kept
                self.phase = stats["phase"]
                if self._end_unplaced is not None and self.phase == Phase.EXECUTE:
                    self.ended_at = self._end_unplaced  # the run's end, heard before the phase was
            else:
                self.on_event("phase", stats["phase"], None)

    def on_event(self, kind: str, what: str, t: float | None, at: float | None = None) -> None:
        if kind == "phase":
            self.phase = what
            self.plant, self._speed_ref, self._end_unplaced = {}, None, None
            for g in self.generators:
                self.trend[g].clear()
            return
        when = f"t = {t:7.2f} s" if t is not None else " " * 11
        self.events.append(f"{when}  {kind}: {what}")
        if kind == "end" and self.phase == Phase.EXECUTE:
            self.ended_at = time.time() if at is None else at
        elif kind == "end" and self.phase is None:  # the end of a phase not yet known: the run's if it is execution
            self._end_unplaced = time.time() if at is None else at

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
        src = self.plant.get(f"src:{gen}")
        return SOURCE_LABEL.get(src) or (src[:8].upper() if isinstance(src, str) and src.isidentifier() else "-")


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


ALERT_SOURCES = ("offline", "missing")  # a row in one of these sources, or on a link not ok, is never left out
ALERT_LINKS = ("degraded", "down")
MIN_EVENTS = 2  # the event lines kept when the generators need the room
MIN_TREND = 6  # fewer samples than this fit: no trend column


def render(state: MonitorState, now: float, hint: str = "q or Ctrl-C: leave (the run goes on)", reserve: int = 0):
    """The view of ``state`` at wall clock ``now`` (s since the epoch) as a rich renderable,
    with ``hint`` (the keys) at the bottom. It lays itself out for the console it is drawn
    on, less ``reserve`` lines (drawn above it by someone else, e.g. progress bars): see
    ``layout``."""
    return _View(state, now, hint, reserve)


class _View:
    """``render``'s renderable: the layout is made when rich draws it, for its width and height."""

    def __init__(self, state: MonitorState, now: float, hint: str, reserve: int):
        self.state, self.now, self.hint, self.reserve = state, now, hint, reserve

    def __rich_console__(self, console, options):
        from rich.console import Group

        height = max(1, (options.height or options.max_height or console.height) - self.reserve)
        yield Group(*layout(self.state, self.now, self.hint, console, options.update(height=None), height))


def layout(state: MonitorState, now: float, hint: str, console, options, height: int) -> list:
    """The view's parts for a console ``options.max_width`` wide and ``height`` lines high.

    Top to bottom: the head (run, phase, simulated time, speed), the silence line if any, one
    row per generator, the FL panel in training, the last events (up to 8), the hint. When
    every generator's row fits (with at least ``MIN_EVENTS`` event lines), every row is shown
    in the case's order; otherwise the rows that fit go to the most disturbed generators (any
    whose source is offline or missing or whose link is degraded or down first, then by the
    largest |omega| of its trend) still in the case's order, and one line below the table says
    how many are left out, the largest |omega| among them and their names. The omega trend
    column shows the latest samples that fit the width (``TREND`` at most; narrower headers
    first, no column under ``MIN_TREND``)."""
    from rich.text import Text

    width = options.max_width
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
    top = [Text(head, style="bold")]
    quiet = state.silence(now)
    if quiet is not None:
        top.append(Text(quiet, style="bold yellow" if state.heard_at is None else "bold red"))
    fl = _fl_panel(state, a, width) if a.get("phase") == Phase.TRAIN or state.phase == Phase.TRAIN else []
    bottom = [Text(hint, style="dim")]
    events = list(state.events)  # one copy: under testbed up, Zenoh threads append while this draws

    def lines(parts) -> int:
        return sum(len(console.render_lines(x, options, pad=False)) for x in parts)

    gens = list(state.generators)
    room = height - lines(top) - lines(fl) - lines(bottom) - 1 - 1  # the events' and the table's headers
    n_events = max(1, len(events))
    if len(gens) <= room - min(MIN_EVENTS, n_events):
        shown, n_events = gens, min(n_events, max(1, room - len(gens)))
    else:
        n_events = min(MIN_EVENTS, n_events)
        shown = _most_disturbed(state, p, max(1, room - n_events - 1))
    table, hidden = _generator_table(state, p, shown, console, options), [g for g in gens if g not in shown]
    parts = [*top, table]
    if hidden:
        parts.append(_hidden_line(state, p, hidden, len(shown)))
    parts += fl
    tail = events[-n_events:] if events else []
    parts.append(Text("events:", end="\n"))
    parts += [Text(f"  {e}", no_wrap=True, overflow="ellipsis") for e in tail] or [Text("  (none yet)")]
    return parts + bottom


def _peak(state: MonitorState, p: dict, g: str) -> float | None:
    """The largest |omega| of ``g``'s trend (its current omega without one); None: no data."""
    vals = list(state.trend.get(g, ()))
    if vals:
        return max(abs(v) for v in vals)
    w = p.get(f"w:{g}")
    return None if w is None else abs(w)


def _alert(state: MonitorState, p: dict, g: str) -> bool:
    return state.source(g) in ALERT_SOURCES or p.get(f"wan:{g}") in ALERT_LINKS


def _most_disturbed(state: MonitorState, p: dict, n: int) -> list[str]:
    """The ``n`` generators to show when not all fit (see ``layout``), in the case's order."""
    gens = list(state.generators)
    rank = sorted(range(len(gens)), key=lambda i: (not _alert(state, p, gens[i]),
                                                   -(_peak(state, p, gens[i]) or -1.0), i))
    keep = set(rank[:n])
    return [g for i, g in enumerate(gens) if i in keep]


def _hidden_line(state: MonitorState, p: dict, hidden: list[str], shown: int):
    from rich.text import Text

    peaks = [x for x in (_peak(state, p, g) for g in hidden) if x is not None]
    alerts = sum(1 for g in hidden if _alert(state, p, g))
    text = f"+{len(hidden)} more" + (f" within ±{max(peaks):.2g} rad/s" if peaks else "")
    text += f" (rows: the {shown} most disturbed" + (f"; {alerts} left out offline, missing or on a bad link" if alerts
                                                     else "")
    text += "): " + generator_runs(hidden, state.generators)
    return Text(text, style="dim" if not alerts else "bold red", no_wrap=True, overflow="ellipsis")


def _generator_table(state: MonitorState, p: dict, shown: list[str], console, options):
    """One row per generator of ``shown``: the full headers and ``TREND`` samples where they
    fit, otherwise the narrow headers and as many of the latest samples as fit."""
    from rich.table import Table

    trends = {g: list(state.trend.get(g, ())) for g in state.generators}  # copies: Zenoh threads append meanwhile
    scale = max((abs(v) for vals in trends.values() for v in vals), default=None)
    cells = []
    for g in shown:
        name = PLANT if g == state.reference else agent_role(g)
        w, dev, pu = p.get(f"w:{g}"), p.get(f"dev:{g}"), p.get(f"pu:{g}")
        cells.append((g, state.source(g), "-" if w is None else f"{w:+.4f}", "-" if dev is None else f"{dev:+.3f}",
                      "-" if pu is None else f"{pu:+.3f}", p.get(f"wan:{g}", "-"),
                      "yes" if name in state.alive else "no"))

    def table(headers, trend_head, n):
        t = Table(box=None, pad_edge=False, header_style="bold")
        for col in headers:
            t.add_column(col, justify="left" if col in (headers[0], headers[1], headers[5], headers[6]) else "right")
        if trend_head is not None:
            t.add_column(trend_head, justify="left", no_wrap=True)
        for g, row in zip(shown, cells):
            t.add_row(*row, *(() if trend_head is None else (sparkline(trends[g][-n:] if n else [], scale or 0.0),)))
        return t

    width = options.max_width
    full = ("gen", "control", "omega rad/s", "delta-delta* rad", "P_u pu", "link", "alive")
    trend_head = "omega trend" if scale is None else f"omega trend (±{scale:.2g} rad/s)"
    room = width - console.measure(table(full, None, 0), options=options).maximum - 2
    if room >= max(TREND, len(trend_head)):
        return table(full, trend_head, TREND)
    narrow = ("gen", "control", "omega rad/s", "δ-δ* rad", "P_u pu", "link", "alive")
    trend_head = "trend" if scale is None else f"trend ±{scale:.2g}"
    room = width - console.measure(table(narrow, None, 0), options=options).maximum - 2
    n = min(TREND, room)
    return table(narrow, trend_head, n) if n >= max(MIN_TREND, len(trend_head)) else table(narrow, None, 0)


def _fl_panel(state: MonitorState, a: dict, width: int) -> list:
    """The FL lines: round, participants, loss; the weights in the case's order on one line,
    or, when they do not fit, the largest that do and how many are left out; the clients a
    robust rule excluded."""
    from rich.text import Text

    order = {g: i for i, g in enumerate(state.generators)}
    weights = [(k[7:], v) for k, v in a.items() if k.startswith("weight:")]
    weights.sort(key=lambda kv: (order.get(kv[0], len(order)), kv[0] if kv[0] not in order else ""))
    loss = a.get("last_loss")
    text = (f"FL: round {a.get('round', 0)} / {a.get('rounds', '?')} done, participants "
            f"{a.get('participants', '-')}, updates in {a.get('updates_in', 0)}, mean local loss "
            f"{'-' if loss is None else f'{loss:.3e}'}")
    if weights:
        line = "    weights: " + " ".join(f"{g} {v:.3f}" for g, v in weights)
        if len(line) > width:
            big = sorted(weights, key=lambda kv: -kv[1])
            for k in range(len(big), 0, -1):
                line = f"    weights, largest {k} of {len(big)}: " + " ".join(f"{g} {v:.3f}" for g, v in big[:k])
                if len(line) <= width:
                    break
        text += "\n" + line
    out = [Text(text, overflow="ellipsis")]
    if a.get("excluded"):  # a robust rule left a client out of the last round: flagged
        out.append(Text(f"    flagged (excluded by {a.get('strategy', 'the strategy')} in round {a.get('round')}): "
                        f"{a['excluded']}", style="bold red"))
    return out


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

    gate = RateGate(prefix)  # a flood of one key held to its cap before it is copied (shells.inbox)

    def on_sample(sample):
        if gate.allow(str(sample.key_expr), time.monotonic()):
            inbox.put(("data", str(sample.key_expr), sample.payload.to_bytes()))

    def on_alive(sample):
        import zenoh

        inbox.put(("alive", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    subs = [session.declare_subscriber(key(run_id, "telemetry/**"), on_sample),
            *(session.declare_subscriber(key(run_id, topic), on_sample) for topic in EVENT_TOPICS),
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
                    if not sender_ok(topic, msg.src) or (msg.kind == "telemetry"
                                                         and topic != f"telemetry/{msg.body['role']}"):
                        continue  # one process speaking for another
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
