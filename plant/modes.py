"""The control vocabulary, defined once: the modes a generator can be deployed under and the
sources of the ESS set-point applied at a step.

Both are ``StrEnum``: a member is its string (``Mode.CPFL == "cpfl"``), so scenarios, the
wire (an ``act`` message's ``source``), telemetry, ``events.jsonl`` and ``metrics.json`` carry
the plain strings. ``Source.code`` is the int8 of ``trajectory.npz``'s ``source`` column and
the mode code of the deployment kernel (``plant.control.deployment_setpoints``); the codes
never change (recorded runs are read with them).

What each law needs, where it runs and its formula are the registry's, ``plant/laws/`` (which
also registers a user's laws, with codes 8..127, in ``SOURCE_CODE``).
"""

from __future__ import annotations

from enum import StrEnum


class Mode(StrEnum):
    """A generator's deployed controller (a scenario's ``deployment`` and ``runtime.fallback``)."""

    CPFL = "cpfl"  # the centralized law, commanded by the center from the PDC frame
    DPFL = "dpfl"  # the decentralized law from the generator's own PMU
    NN = "nn"  # the learned global model, local
    NONE = "none"  # no ESS set-point: P_u = 0


class Source(StrEnum):
    """Who computed the set-point applied at a step: a mode, or ``missing`` (no action arrived:
    P_u = 0). The members are in the order of their codes."""

    NONE = "none"
    DPFL = "dpfl"
    CPFL = "cpfl"
    NN = "nn"
    MISSING = "missing"

    @property
    def code(self) -> int:
        """The int8 code of ``trajectory.source`` (0 none, 1 dpfl, 2 cpfl, 3 nn, 4 missing)."""
        return SOURCE_CODE[self]

    @classmethod
    def from_code(cls, code: int) -> Source:
        return _BY_CODE[code]


_BY_CODE = tuple(Source)
SOURCE_CODE: dict[str, int] = {s: i for i, s in enumerate(_BY_CODE)}
"""``trajectory.source`` code by the source's string (an ``act`` message's ``source``): one dict
lookup; the laws registry adds a user's law when it resolves it."""
