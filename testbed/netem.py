"""Emulated WAN links (pure): which copies of a message arrive, and how many steps late.

A ``LinkFault`` names a link by its endpoints (``G3<->center`` both ways, ``G3->center`` one
way; each side a shell-style pattern, so ``*<->aggregator`` is every agent's FL link) and
acts inside a window of simulated seconds (execution) or a range of rounds (training):

| kind | effect on each matching message |
| --- | --- |
| ``link_down`` | lost |
| ``loss`` | lost with probability ``p`` |
| ``latency`` | ``steps`` late |
| ``jitter`` | between 0 and ``steps`` late (uniform) |
| ``duplicate`` | with probability ``p``, a second copy arrives with the first |
| ``reorder`` | with probability ``p``, one step late (so it arrives after its successor) |

Every random choice is a hash of (seed, fault, link, kind, step, round), never of arrival
order or of a shell's sequence numbers: the same scenario and seed decide the same fate for
the same message under ``testbed run`` and ``testbed up``. Status: built and tested here;
the scenario section and the shells' use of it come with the communication-failures issue.
"""

from __future__ import annotations

import fnmatch
import hashlib
from dataclasses import dataclass

FAULT_KINDS = ("link_down", "loss", "latency", "jitter", "duplicate", "reorder")


@dataclass(frozen=True)
class LinkFault:
    kind: str
    link: str  # "A<->B" or "A->B", each side a pattern over endpoint names
    window: tuple[float, float] | None = None  # simulated s, [t0, t1)
    rounds: tuple[int, int] | None = None  # training rounds, [r0, r1] inclusive
    p: float = 1.0
    steps: int = 0

    def __post_init__(self):
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown link fault {self.kind!r} ({', '.join(FAULT_KINDS)})")
        if not 0.0 <= self.p <= 1.0 or self.steps < 0:
            raise ValueError("p must lie in [0, 1] and steps be >= 0")
        if parse_link(self.link) is None:
            raise ValueError(f"a link is 'A<->B' or 'A->B', not {self.link!r}")

    def matches(self, src: str, dst: str) -> bool:
        a, b, both = parse_link(self.link)
        forward = fnmatch.fnmatchcase(src, a) and fnmatch.fnmatchcase(dst, b)
        return forward or (both and fnmatch.fnmatchcase(src, b) and fnmatch.fnmatchcase(dst, a))

    def active(self, t: float | None, rnd: int | None) -> bool:
        """Inside its window (a fault without window or rounds is always on)."""
        if self.window is None and self.rounds is None:
            return True
        if self.window is not None and t is not None and self.window[0] <= t < self.window[1]:
            return True
        return self.rounds is not None and rnd is not None and self.rounds[0] <= rnd <= self.rounds[1]


def parse_link(text: str) -> tuple[str, str, bool] | None:
    """``"A<->B"`` -> (A, B, True); ``"A->B"`` -> (A, B, False); None if neither."""
    if "<->" in text:
        a, _, b = text.partition("<->")
        both = True
    elif "->" in text:
        a, _, b = text.partition("->")
        both = False
    else:
        return None
    a, b = a.strip(), b.strip()
    return (a, b, both) if a and b else None


class LinkEmulator:
    def __init__(self, faults: list[LinkFault], seed: int):
        self.faults = list(faults)
        self.seed = seed

    def _uniform(self, i: int, src: str, dst: str, kind: str, step, rnd, salt: str) -> float:
        h = hashlib.blake2b(f"{self.seed}|{i}|{src}|{dst}|{kind}|{step}|{rnd}|{salt}".encode(), digest_size=8)
        return int.from_bytes(h.digest(), "big") / 2.0**64

    def deliveries(self, src: str, dst: str, kind: str, step: int | None = None, t: float | None = None,
                   rnd: int | None = None) -> list[int]:
        """How late (in steps) each arriving copy of one message from ``src`` to ``dst`` is:
        ``[]`` lost, ``[0]`` on time, ``[0, 0]`` duplicated, ``[3]`` three steps late."""
        delay, copies = 0, 1
        for i, f in enumerate(self.faults):
            if not (f.matches(src, dst) and f.active(t, rnd)):
                continue
            u = self._uniform(i, src, dst, kind, step, rnd, f.kind)
            if f.kind == "link_down" or (f.kind == "loss" and u < f.p):
                return []
            if f.kind == "latency":
                delay += f.steps
            elif f.kind == "jitter":
                delay += min(int(u * (f.steps + 1)), f.steps)
            elif f.kind == "reorder" and u < f.p:
                delay += 1
            elif f.kind == "duplicate" and u < f.p:
                copies += 1
        return [delay] * copies
