"""What the communication did in one run (the ``communication`` section of ``metrics.json``).

From the trajectory: the steps each generator spent under each control source after
activation (a fallback shows up as ``nn`` or ``dpfl`` steps of a ``cpfl`` generator, an
outage as ``none`` or ``missing`` steps). From the roles' counters (their last telemetry
under ``testbed up``, the roles themselves under ``testbed run``): per emulated link and
message kind, the messages sent, delivered on time, late, dropped and duplicated; per
process and topic, the messages rejected as malformed. The fallbacks per generator are the
steps the plant applied a set-point from another source than the generator's deployed
mode (not counting ``missing``): what happened at the machine, the same under either
shell (an agent's own ``fallbacks`` counter, in telemetry, also counts fallbacks whose
set-point was then lost or late). From
``fl_rounds.jsonl``: the rounds that closed with partial participation. From the events:
the process outages.
"""

from __future__ import annotations

import numpy as np

from fedgrid.plant import laws
from fedgrid.plant.modes import Source
from fedgrid.testbed.contracts.netem import merge_ledgers

OUTAGE_KINDS = ("process_killed", "process_restarted", "process_paused", "process_resumed", "process_exit",
                "process_hung", "process_unkillable", "phase_restarted")


def control_steps(source: np.ndarray, gens, k_act: int) -> dict[str, dict[str, int]]:
    """Steps from activation on under each control source, per generator (non-zero only)."""
    tail = source[k_act:]
    out = {}
    for i, g in enumerate(gens):
        counts = np.bincount(tail[:, i].astype(np.int64), minlength=len(Source))
        out[str(g)] = {laws.source_name(code): int(n) for code, n in enumerate(counts) if n}
    return out


def training_rounds(rows: list[dict] | None, clients) -> dict | None:
    """Rounds, participants per round and the rounds without every client, from the records
    of ``fl_rounds.jsonl`` (``rundir.read_rounds_if_any``; None: no training)."""
    if rows is None:
        return None
    partial = [r["round"] for r in rows if len(r["participants"]) < len(clients)]
    return {"rounds": len(rows), "participants": [len(r["participants"]) for r in rows], "partial_rounds": partial,
            "contiguous": [r["round"] for r in rows] == list(range(1, len(rows) + 1))}


def fallbacks(control: dict[str, dict[str, int]], deployment: dict[str, str]) -> dict[str, int]:
    deployed = {g: laws.resolve(spec).name for g, spec in deployment.items()}  # a user's module:Class by its name
    return {g: sum(n for src, n in counts.items() if src not in (deployed.get(g), Source.MISSING))
            for g, counts in control.items()}


def communication(stats: dict[str, dict], events: list[dict], rounds: list[dict] | None, clients,
                  control: dict[str, dict[str, int]], deployment: dict[str, str]) -> dict:
    """``stats``: the counters of every process by name (``train/<role>`` for the training);
    ``rounds``: the records of ``fl_rounds.jsonl`` (None: no training); ``control``: ``control_steps``."""
    malformed: dict[str, dict[str, int]] = {}
    for name, st in stats.items():
        for key, n in st.items():
            if key.startswith("malformed:") and n:
                malformed.setdefault(name, {})[key[len("malformed:"):]] = n
    return {
        "links": merge_ledgers(list(stats.values())),
        "malformed": malformed,
        "fallbacks": fallbacks(control, deployment),
        "training": training_rounds(rounds, clients),
        "outages": [e for e in events if e.get("kind") in OUTAGE_KINDS],
        "units": {"links": "messages per link and kind: sent, delivered (on time), late, dropped, duplicated",
                  "fallbacks": "steps after activation under another source than the deployed mode (not missing)"},
    }
