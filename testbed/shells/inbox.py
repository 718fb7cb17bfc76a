"""The Zenoh shell's inbox: what the session's callback threads hand the main loop, one
bounded lane per topic, drained round robin, so that one sender who floods its own topic
costs the others nothing but its share.

Every topic has one owner (``protocol.TOPICS``; a sender with a valid credential can only
publish on its own), so a lane per topic is a lane per sender and topic. A lane holds at
most ``LANE_CAPACITY`` messages; what arrives beyond is dropped at once, in the callback
(no copy, no decoding), and counted per lane: the main loop hears of it (``floods``) and
names the flooder. An honest sender never has more than a few messages waiting on one topic
(one action per step, one update per round), so the capacity is a flood's, never theirs.

Control items (liveliness changes, queries to the role's queryable) have a lane of their own
that is never bounded and always served first: a flood cannot hide a peer's death.

``get(timeout)`` blocks until an item or the timeout (s); thread-safe ``put`` from any thread.
"""

from __future__ import annotations

import threading
from collections import deque

LANE_CAPACITY = 256  # messages waiting on one topic before the rest is dropped
CONTROL = "\0control"  # the lane of liveliness changes and queries


class FairInbox:
    def __init__(self, capacity: int = LANE_CAPACITY):
        self.capacity = capacity
        self._lanes: dict[str, deque] = {}
        self._ready: deque[str] = deque()  # lanes with items, in turn (each at most once)
        self._control: deque = deque()
        self._cv = threading.Condition(threading.Lock())
        self.dropped: dict[str, int] = {}  # per lane: messages dropped since the start
        self._unreported: dict[str, int] = {}  # per lane: dropped since the main loop last asked (``floods``)

    def full(self, lane: str) -> bool:
        """Whether a message for ``lane`` would be dropped now (a cheap look before copying it);
        counts it as dropped when so."""
        with self._cv:
            q = self._lanes.get(lane)
            if q is None or len(q) < self.capacity:
                return False
            self.dropped[lane] = self.dropped.get(lane, 0) + 1
            self._unreported[lane] = self._unreported.get(lane, 0) + 1
            return True

    def put(self, lane: str, item) -> bool:
        """Queue ``item`` on ``lane``; False (and counted) when the lane is full."""
        with self._cv:
            if lane == CONTROL:
                self._control.append(item)
            else:
                q = self._lanes.get(lane)
                if q is None:
                    q = self._lanes[lane] = deque()
                if len(q) >= self.capacity:
                    self.dropped[lane] = self.dropped.get(lane, 0) + 1
                    self._unreported[lane] = self._unreported.get(lane, 0) + 1
                    return False
                if not q:
                    self._ready.append(lane)
                q.append(item)
            self._cv.notify()
            return True

    def get(self, timeout: float):
        """The next item (control first, then one per lane in turn), or None after ``timeout`` s."""
        with self._cv:
            if not self._control and not self._ready:
                self._cv.wait(timeout)
            if self._control:
                return self._control.popleft()
            if not self._ready:
                return None
            lane = self._ready.popleft()
            q = self._lanes[lane]
            item = q.popleft()
            if q:
                self._ready.append(lane)
            return item

    def floods(self) -> dict[str, int]:
        """Per lane, the messages dropped since the last call (empty: none)."""
        with self._cv:
            out, self._unreported = self._unreported, {}
            return out

    def __len__(self) -> int:
        with self._cv:
            return len(self._control) + sum(len(q) for q in self._lanes.values())
