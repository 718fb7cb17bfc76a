"""Which FL clients a round waits for (the round runner's part; sans-IO, pure state).

A client is *present* while its liveliness token is up; one that has not *joined* yet (never
seen present) is waited for while the join window is open (``runtime.start_timeout_s`` from
the runner's start); one that did not answer a round in time is *unresponsive* and not waited
for until it answers again. ``absent`` holds the clients reported lost, so that each loss and
each return is reported once (the runner turns the answers into ``client_lost`` and
``client_back`` events).
"""

from __future__ import annotations


class Attendance:
    def __init__(self, expected: list[str], join_timeout_s: float):
        self.expected = set(expected)
        self.join_timeout_s = join_timeout_s
        self.present: set[str] = set()  # clients whose liveliness token is up
        self.joined: set[str] = set()  # clients seen present at least once
        self.unresponsive: set[str] = set()  # timed out in a round: not waited for until they answer
        self.absent: set[str] = set()  # clients reported lost (reported back when they return)
        self.join_deadline: float | None = None  # s, the end of the join window (None: closed)

    def open_window(self, now: float) -> None:
        self.join_deadline = now + self.join_timeout_s

    def joining(self, now: float) -> bool:
        return self.join_deadline is not None and now < self.join_deadline

    def waited_for(self, reachable: set[str], now: float) -> set[str]:
        """Of ``reachable``, the clients a round waits for: not unresponsive, and present (or
        not yet joined while the join window is open)."""
        joining = self.joining(now)
        return {c for c in reachable if c not in self.unresponsive
                and (c in self.present or (joining and c not in self.joined))}

    def close_window(self) -> list[str]:
        """The join window is over: the clients that never joined (now absent), sorted."""
        self.join_deadline = None
        return sorted(self.expected - self.joined)

    def window_open_for_some(self) -> bool:
        """Whether the join window still matters (it is open and someone has not joined)."""
        return self.join_deadline is not None and self.joined != self.expected

    def lost(self, client: str) -> None:
        self.absent.add(client)

    def back(self, client: str) -> bool:
        """Whether ``client``, reported lost, is back (to be reported once)."""
        if client in self.absent:
            self.absent.discard(client)
            return True
        return False
