"""The Zenoh shell's inbox: what the session's callback threads hand the main loop, one
bounded lane per topic, drained round robin, so that one sender who floods its own topic
costs the others nothing but its share.

Every topic has one owner (``protocol.TOPICS``; a sender with a valid credential can only
publish on its own), so a lane per topic is a lane per sender and topic. A lane holds at
most ``LANE_CAPACITY`` messages; what arrives beyond is dropped at once, in the callback
(no copy, no decoding), and counted per lane: the main loop hears of it (``floods``) and
names the flooder. An honest sender never has more than a few messages waiting on one topic
(one action per step, one update per round), so the capacity is a flood's, never theirs.

Liveliness changes have a lane of their own, always served first (a flood cannot hide a
peer's death), and bounded by coalescing (``put_peer``): a token cannot be rate-capped at the
router, so a peer that flaps its own token as fast as it can has at most two changes waiting,
the first and the last (gone then back: it restarted), whatever it sent in between. Queries
to the role's queryable (``QUERIES``, capped at the router per asker) are a bounded lane like
a topic's.

The router's caps (``access.rate_caps``) hold per key and per link: a liar opening many
sessions with one credential gets the cap once per session. ``RateGate`` holds a key to its
cap at the receiver whatever the number of sessions: a token bucket per key at ``max_hz``
that holds ``GATE_BURST`` messages, looked at in the callback before anything is copied. An
honest sender paces itself at half the cap (``shells.pacing``), so its bucket is full
whenever it sends: only a burst of more than ``GATE_BURST`` messages squeezed together on the
way, or a liar on that key, meets an empty one.

``get(timeout)`` blocks until an item or the timeout (s); thread-safe ``put`` from any thread.
"""

from __future__ import annotations

import threading
from collections import deque

from fedgrid.testbed.contracts.protocol import max_hz

LANE_CAPACITY = 256  # messages waiting on one topic before the rest is dropped
GATE_BURST = 32  # messages one key's bucket holds (RateGate)
CONTROL = "\0control"  # the lane of liveliness changes (and of anything a test puts there)
QUERIES = "\0queries"  # the lane of queries to the role's queryable


class FairInbox:
    def __init__(self, capacity: int = LANE_CAPACITY):
        self.capacity = capacity
        self._lanes: dict[str, deque] = {}
        self._ready: deque[str] = deque()  # lanes with items, in turn (each at most once)
        self._control: deque = deque()
        self._peers: dict[str, list] = {}  # liveliness key -> its changes waiting, in order (at most 2)
        self._peer_order: deque[str] = deque()  # the keys with changes waiting, in arrival order
        self.coalesced = 0  # liveliness changes merged away (a flapping token)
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

    def refuse(self, lane: str) -> None:
        """Count a message for ``lane`` dropped before it was queued (``RateGate``)."""
        with self._cv:
            self.dropped[lane] = self.dropped.get(lane, 0) + 1
            self._unreported[lane] = self._unreported.get(lane, 0) + 1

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

    def put_peer(self, peer_key: str, alive: bool, item) -> None:
        """Queue a liveliness change ``item`` (``alive``: the token appeared) of ``peer_key``,
        served before every lane. A peer's changes waiting are kept to the first and the last
        (a change of state, or none); the ones between are dropped and counted (``coalesced``)."""
        with self._cv:
            waiting = self._peers.get(peer_key)
            if waiting is None:
                self._peers[peer_key] = [(alive, item)]
                self._peer_order.append(peer_key)
            else:
                waiting.append((alive, item))
                if len(waiting) > 2:  # the first and the last, unless they agree: then the last alone
                    first, last = waiting[0], waiting[-1]
                    self.coalesced += len(waiting) - (1 if first[0] == last[0] else 2)
                    waiting[:] = [last] if first[0] == last[0] else [first, last]
            self._cv.notify()

    def _next_peer(self):
        peer_key = self._peer_order[0]
        waiting = self._peers[peer_key]
        _, item = waiting.pop(0)
        if not waiting:
            del self._peers[peer_key]
            self._peer_order.popleft()
        return item

    def get(self, timeout: float):
        """The next item (liveliness and control first, then one per lane in turn), or None
        after ``timeout`` s."""
        with self._cv:
            if not self._control and not self._ready and not self._peer_order:
                self._cv.wait(timeout)
            if self._peer_order:
                return self._next_peer()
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
            return (len(self._control) + sum(len(q) for q in self._lanes.values())
                    + sum(len(w) for w in self._peers.values()))


class RateGate:
    """Per key, a token bucket at its put cap (``protocol.max_hz`` of the topic after
    ``prefix``) holding ``burst`` messages; an uncapped key always passes. Thread-safe."""

    def __init__(self, prefix: str = "", burst: int = GATE_BURST):
        self.prefix, self.burst = prefix, float(burst)
        self._rates: dict[str, float | None] = {}
        self._buckets: dict[str, list[float]] = {}  # key -> [tokens, when last looked at]
        self._lock = threading.Lock()

    def allow(self, key_expr: str, now: float) -> bool:
        """Whether a message on ``key_expr`` arriving at ``now`` (monotonic s) may pass."""
        rate = self._rates.get(key_expr, -1.0)
        if rate == -1.0:
            rate = self._rates[key_expr] = max_hz(key_expr.removeprefix(self.prefix))
        if rate is None:
            return True
        with self._lock:
            bucket = self._buckets.get(key_expr)
            if bucket is None:
                bucket = self._buckets[key_expr] = [self.burst, now]
            tokens = min(self.burst, bucket[0] + max(0.0, now - bucket[1]) * rate)
            bucket[1] = now
            if tokens >= 1.0:
                bucket[0] = tokens - 1.0
                return True
            bucket[0] = tokens
            return False
