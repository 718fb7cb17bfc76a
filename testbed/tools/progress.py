"""Progress of ``testbed up``, per phase, from the telemetry of the phase's main role.

The plant's simulated time drives ``collect`` and ``execute``, the aggregator's completed
rounds drive ``train``. On a terminal: one ``rich`` progress bar per phase; otherwise plain
lines (every ``period_s`` while stepping, and whenever a round completes), which is what logs
and tests read.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from fedgrid.testbed.contracts.names import AGGREGATOR, ORCHESTRATOR, PLANT, Phase
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.runs.observer import RunObserver
from fedgrid.testbed.tools.monitor import MonitorState, render


@dataclass
class Progress(RunObserver):
    scenario: Scenario
    stream: object = sys.stdout
    period_s: float = 2.0
    phase: str = Phase.EXECUTE
    prefix: str = ""
    last: dict | None = None  # the plant's latest telemetry
    first_stepping: dict | None = None
    fl: dict | None = None  # the aggregator's latest telemetry
    _printed: float = 0.0
    _last_line: str | None = None
    _bars: object = None
    _tasks: dict = field(default_factory=dict)
    monitor: object = None  # on a terminal: the live view (testbed.monitor) drawn under the bars

    def __post_init__(self):
        if getattr(self.stream, "isatty", lambda: False)():
            from rich.console import Console
            from rich.progress import BarColumn, TaskProgressColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as Bars

            monitor = self.monitor = MonitorState(generators=self.scenario.generators,
                                                  reference=self.scenario.reference)

            class BarsAndMonitor(Bars):
                def get_renderables(self):
                    yield self.make_tasks_table(self.tasks)
                    yield render(monitor, time.time(), hint="Ctrl-C: stop the run", reserve=len(self.tasks))

            self._bars = BarsAndMonitor(TextColumn("{task.description:>8}"), BarColumn(), TaskProgressColumn(),
                                        TimeElapsedColumn(), TextColumn("{task.fields[detail]}"),
                                        console=Console(file=self.stream), refresh_per_second=4)
            self._bars.start()

    # --- input --------------------------------------------------------------------------------

    @property
    def wants_liveliness(self) -> bool:
        return self.monitor is not None

    def attach(self, run_id: str) -> None:
        if self.monitor is not None:
            self.monitor.run_id = run_id

    def on_event(self, kind: str, what: str, t: float | None) -> None:
        if self.monitor is not None:
            self.monitor.on_event(kind, what, t)

    def on_alive(self, name: str, alive: bool) -> None:
        if self.monitor is not None:
            self.monitor.on_alive(name, alive)

    def start_phase(self, phase: str, labelled: bool) -> None:
        self.phase, self.prefix = phase, f"[{phase}] " if labelled else ""
        if self.monitor is not None:
            self.monitor.on_event("phase", phase, None)
        self.last = self.first_stepping = self.fl = None
        self._last_line = None
        if self._bars is not None:
            total = {Phase.COLLECT: self.scenario.training.horizon if self.scenario.training else 0,
                     Phase.TRAIN: self.scenario.federation.rounds if self.scenario.federation else 0,
                     Phase.EXECUTE: self.scenario.plant.horizon}[phase]
            self._tasks[phase] = self._bars.add_task(phase, total=total, detail="starting")

    def on_telemetry(self, role: str, stats: dict) -> None:
        if self.monitor is not None:
            self.monitor.on_telemetry(role, stats)
        if role == AGGREGATOR:
            self.fl = stats
        elif role == PLANT:
            if stats.get("state") == "stepping" and self.first_stepping is None:
                self.first_stepping = stats
            self.last = stats

    # --- output -------------------------------------------------------------------------------

    def detail(self) -> str | None:
        if self.phase == Phase.TRAIN:
            f = self.fl
            if not f or "round" not in f:
                return None
            loss = f"  mean local loss {f['last_loss']:.3e}" if f.get("last_loss") is not None else ""
            return f"round {f['round']} / {f['rounds']} done{loss}"
        s = self.last
        if not s or s.get("state") not in ("stepping", "done"):
            return None
        text = f"t = {s['t']:.2f} / {s['horizon']:g} s"
        rate = self.steps_per_s()
        if rate:
            text += f"  {rate:.0f} steps/s  {rate * self.scenario.plant.dt:.2f}x real time"
        if s.get("missing_actions"):
            text += f"  missing actions: {s['missing_actions']}"
        return text

    def line(self) -> str | None:
        d = self.detail()
        return None if d is None else self.prefix + d

    def say(self, text: str) -> None:
        """A line of its own (an event), above the bars on a terminal."""
        if self._bars is not None:
            self._bars.console.print(self.prefix + text, highlight=False)
        else:
            print(self.prefix + text, file=self.stream, flush=True)

    def tick(self, force: bool = False) -> None:
        if self.monitor is not None:  # the orchestrator is alive: its telemetry, which its session sends only to others
            self.monitor.on_telemetry(ORCHESTRATOR, {"phase": self.phase})
        if self._bars is not None:
            self._update_bar()
            return
        now = time.monotonic()
        text = self.line()
        if not text:
            return
        due = now - self._printed >= self.period_s if self.phase != Phase.TRAIN else text != self._last_line
        if force or due:
            print(text, file=self.stream, flush=True)
            self._printed, self._last_line = now, text

    def _update_bar(self) -> None:
        task = self._tasks.get(self.phase)
        detail = self.detail()
        if task is None or detail is None:
            return
        done = self.fl.get("round", 0) if self.phase == Phase.TRAIN else self.last.get("t", 0.0)
        self._bars.update(task, completed=done, detail=detail)

    def close(self) -> None:
        if self._bars is not None:
            self._update_bar()
            self._bars.stop()
            self._bars = None

    def steps_per_s(self) -> float | None:
        last, first = self.last, self.first_stepping
        if last and first and last["wall_time"] > first["wall_time"]:
            return (last["step"] - first["step"]) / (last["wall_time"] - first["wall_time"])
        return None
