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
| ``pmu_loss`` | field wiring ``plant->Gi`` (the PMU frame to the agent): lost with probability ``p`` |
| ``actuator_loss`` | field wiring ``Gi->plant`` (the ESS set-point): lost with probability ``p`` |

Endpoints are the generators (``G1`` .. ``G10`` on IEEE 39), ``center``, ``aggregator`` and
``plant``. The WAN kinds never touch the field wiring (a link with ``plant`` at one end), and
the field kinds touch nothing else: a wildcard cannot take a generator's local wiring down by
accident.

Every random choice is a hash of (seed, fault, link, kind, step, round), never of arrival
order or of a shell's sequence numbers: the same scenario and seed decide the same fate for
the same message under ``testbed run`` and ``testbed up``.

The roles apply it (``Links``): the receiving role drops a lost message and counts it, and a
role that waits for a message looks its fate up instead of waiting for a deadline, so an
emulated loss costs no wall time.
"""

from __future__ import annotations

import fnmatch
import hashlib
from dataclasses import dataclass

from fedgrid.testbed.contracts.names import PLANT

WAN_KINDS = ("link_down", "loss", "latency", "jitter", "duplicate", "reorder")
FIELD_KINDS = ("pmu_loss", "actuator_loss")
FAULT_KINDS = WAN_KINDS + FIELD_KINDS
DRAWN_KINDS = ("loss", "jitter", "duplicate", "reorder", "pmu_loss", "actuator_loss")  # their fates draw from the seed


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
        if (PLANT in (src, dst)) != (self.kind in FIELD_KINDS):
            return False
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
        self._on_link: dict[tuple[str, str], list[int]] = {}

    def faults_on(self, src: str, dst: str) -> list[int]:
        """Indices of the faults that name the link ``src -> dst`` (cached)."""
        found = self._on_link.get((src, dst))
        if found is None:
            found = self._on_link[(src, dst)] = [i for i, f in enumerate(self.faults) if f.matches(src, dst)]
        return found

    def _uniform(self, i: int, src: str, dst: str, kind: str, step, rnd, salt: str) -> float:
        h = hashlib.blake2b(f"{self.seed}|{i}|{src}|{dst}|{kind}|{step}|{rnd}|{salt}".encode(), digest_size=8)
        return int.from_bytes(h.digest(), "big") / 2.0**64

    def deliveries(self, src: str, dst: str, kind: str, step: int | None = None, t: float | None = None,
                   rnd: int | None = None) -> list[int]:
        """How late (in steps) each arriving copy of one message from ``src`` to ``dst`` is:
        ``[]`` lost, ``[0]`` on time, ``[0, 0]`` duplicated, ``[3]`` three steps late."""
        delay, copies = 0, 1
        for i in self.faults_on(src, dst):
            f = self.faults[i]
            if not f.active(t, rnd):
                continue
            u = self._uniform(i, src, dst, kind, step, rnd, f.kind)
            if f.kind == "link_down" or (f.kind in ("loss", "pmu_loss", "actuator_loss") and u < f.p):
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


ON_TIME = [0]
OUTCOMES = ("sent", "delivered", "late", "dropped", "duplicated")


class Links:
    """One role's view of the emulated links: the fate of each message it sends or waits
    for, and a ledger per link and kind of what became of them (only links that a fault
    names are counted; every other message is delivered on time)."""

    def __init__(self, faults: list[LinkFault] | tuple = (), seed: int = 0):
        self.emulator = LinkEmulator(list(faults), seed) if faults else None
        self.ledger: dict[tuple[str, str], dict[str, int]] = {}

    def fate(self, src: str, dst: str, kind: str, step: int | None = None, t: float | None = None,
             rnd: int | None = None) -> list[int]:
        """``deliveries`` of the emulator, counted once in the ledger (call it once per message)."""
        em = self.emulator
        if em is None or not em.faults_on(src, dst):
            return ON_TIME
        copies = em.deliveries(src, dst, kind, step, t, rnd)
        row = self.ledger.get((f"{src}->{dst}", kind))
        if row is None:
            row = self.ledger[(f"{src}->{dst}", kind)] = dict.fromkeys(OUTCOMES, 0)
        row["sent"] += 1
        if not copies:
            row["dropped"] += 1
        else:
            row["late" if copies[0] else "delivered"] += 1
            row["duplicated"] += len(copies) - 1
        return copies

    def peek(self, src: str, dst: str, kind: str, step: int | None = None, t: float | None = None,
             rnd: int | None = None) -> list[int]:
        """The same fate as ``fate``, not counted (for a role that plans on a message the
        other end will send)."""
        em = self.emulator
        return ON_TIME if em is None or not em.faults_on(src, dst) else em.deliveries(src, dst, kind, step, t, rnd)

    def stats(self) -> dict[str, int]:
        """Flat counters for telemetry: ``link:<src>-><dst>:<kind>:<outcome>`` (non-zero only)."""
        return {f"link:{link}:{kind}:{o}": n for (link, kind), row in self.ledger.items() for o, n in row.items() if n}


def merge_ledgers(stats: list[dict]) -> dict[str, dict[str, dict[str, int]]]:
    """The ``link:...`` counters of several roles' stats as ``{link: {kind: {outcome: n}}}``."""
    out: dict[str, dict[str, dict[str, int]]] = {}
    for st in stats:
        for name, n in st.items():
            if not name.startswith("link:") or not isinstance(n, int):
                continue
            _, link, kind, outcome = name.split(":")
            row = out.setdefault(link, {}).setdefault(kind, dict.fromkeys(OUTCOMES, 0))
            row[outcome] = row.get(outcome, 0) + n
    return out
