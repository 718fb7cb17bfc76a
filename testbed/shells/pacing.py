"""An honest sender's send clock: never two puts (or queries) on one capped key closer than
the router lets through.

The router caps every key a process other than the plant may write (``access.rate_caps``,
Zenoh's ``downsampling``): what comes less than 1 / ``max_hz`` s after the last message it
let through on that key is dropped. That is a minimum spacing, not a token bucket, so two
honest messages a few microseconds apart (a heartbeat and the role's last telemetry, two
readies answering two syncs that arrived together) would lose the second. The shells
therefore pace themselves: ``Pacer.wait(topic)`` returns once ``protocol.pace_interval``
(``PACE_FACTOR`` / ``max_hz``: twice the router's spacing, a slack for the jitter between
the sender and the router) has passed since its last message on that key, sleeping the
remainder (at most that interval: 0.2 ms on ``act`` and ``cmd``, 100 ms on telemetry), and
never drops anything. An uncapped key (the plant's) costs a dictionary look-up.

Under lockstep an agent's actions and the center's commands are a whole step apart, far
more than 0.2 ms, so the lockstep never waits here (``testbed bench transport``,
docs/results.md "Speed").

``Pacer.delay`` and ``Pacer.sent`` are the pure part (a clock passed in), ``wait`` the
blocking one; a ``Pacer`` is thread-safe (the orchestrator publishes from several threads).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from fedgrid.testbed.contracts.protocol import pace_interval


class Pacer:
    def __init__(self, interval: Callable[[str, str], float | None] = pace_interval,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep):
        self.interval, self.clock, self.sleep = interval, clock, sleep
        self._last: dict[tuple[str, str], float] = {}  # (how, topic) -> when the last one left
        self._lock = threading.Lock()
        self.waited = 0  # how many puts had to wait
        self.waited_s = 0.0  # and for how long in all

    def delay(self, topic: str, now: float, how: str = "put") -> float:
        """How long a message on ``topic`` sent at ``now`` must wait (s; 0: it may go)."""
        gap = self.interval(topic, how)
        last = self._last.get((how, topic))
        return 0.0 if gap is None or last is None else max(0.0, last + gap - now)

    def sent(self, topic: str, at: float, how: str = "put") -> None:
        """Record that a message on ``topic`` left at ``at``."""
        if self.interval(topic, how) is not None:
            self._last[(how, topic)] = at

    def wait(self, topic: str, how: str = "put") -> float:
        """Block until a message on ``topic`` may leave, and count it as sent now; the wait (s)."""
        if self.interval(topic, how) is None:
            return 0.0
        with self._lock:  # one sender at a time per pacer: the spacing holds across threads
            waited = 0.0
            while (d := self.delay(topic, self.clock(), how)) > 0.0:
                self.sleep(d)
                waited += d
            self.sent(topic, self.clock(), how)
            if waited:
                self.waited += 1
                self.waited_s += waited
            return waited


class PacedPublisher:
    """A Zenoh publisher whose ``put`` goes through a pacer (for the orchestrator's and the
    remote launcher's own publishers; the node's shell paces in ``send``)."""

    def __init__(self, publisher, topic: str, pacer: Pacer):
        self.publisher, self.topic, self.pacer = publisher, topic, pacer

    def put(self, payload) -> None:
        self.pacer.wait(self.topic)
        self.publisher.put(payload)
