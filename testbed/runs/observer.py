"""What a run tells whoever watches it, as one interface: this base is silent.

``testbed up`` and ``testbed experiment`` pass the tools' ``Progress`` (progress lines or bars,
and on a terminal the live view); a benchmark or a test passes nothing. Times are the
plant's simulated time in s, or None where an event has none.
"""

from __future__ import annotations


class RunObserver:
    wants_liveliness = False  # True: on_alive is called for every process's liveliness token

    def attach(self, run_id: str) -> None:
        """The run has an id (and a bus): called once, before the first phase."""

    def start_phase(self, phase: str, labelled: bool) -> None:
        """``phase`` starts; ``labelled``: the run has several phases."""

    def on_telemetry(self, role: str, stats: dict) -> None:
        """A process's latest counters (``telemetry/<role>``)."""

    def on_event(self, kind: str, what: str, t: float | None) -> None:
        """An event of the run (recorded or only published)."""

    def on_alive(self, name: str, alive: bool) -> None:
        """A process's liveliness token appeared (True) or went (False)."""

    def say(self, text: str) -> None:
        """A line for the user."""

    def tick(self, force: bool = False) -> None:
        """Called about every 50 ms while a phase runs."""

    def close(self) -> None:
        """The run is over."""
