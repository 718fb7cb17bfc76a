"""``testbed bench scale``: how ``testbed up`` grows with the number of agents.

One lockstep run per shipped case, smallest first (Kundur 3 agents, IEEE 14 4, IEEE 39 9,
WECC 28, NPCC 45), under CPFL at every generator on the case's fault F1 (3 hops per step:
plant -> center -> agent -> plant). Per case: the processes, the start-up (``up``'s start to
the plant's first step, s), the lockstep rate (steps/s of the plant from its first step to
its last) and what that is against real time (``dt`` = 0.01 s: 100 steps/s is 1x), the
messages every process put per step (telemetry included; the sum of the roles' ``sent``),
and memory: the peak of the summed proportional set size (PSS: a forked role's pages
shared with the fork server count in shares) of the run's processes and the median resident
size of an agent, sampled every 0.2 s while the run steps (``/proc/PID/smaps_rollup``).
"""

from __future__ import annotations

import json
import statistics
import tempfile
import threading
from pathlib import Path

from fedgrid.plant.network import load_case
from fedgrid.testbed.contracts.names import PLANT
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.runs.orchestrator import up

CASES = ("kundur", "ieee14", "ieee39", "wecc", "npcc")  # 3, 4, 9, 28, 45 agents
SAMPLE_S = 0.2  # s between memory samples


def _memory_kb(pid: int) -> tuple[int, int] | None:
    """(PSS, RSS) of ``pid`` in kB, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/smaps_rollup").read_text()
    except OSError:
        return None
    fields = {line.split(":")[0]: int(line.split()[1]) for line in text.splitlines()[1:] if line.split()[1:2]}
    return fields.get("Pss", 0), fields.get("Rss", 0)


class _Sampler(threading.Thread):
    """Samples the memory of the processes ``processes.json`` names while ``stop`` is not set."""

    def __init__(self, out: Path):
        super().__init__(daemon=True)
        self.out, self.stop = out, threading.Event()
        self.peak_pss_kb, self.rss_kb = 0, {}

    def run(self) -> None:
        while not self.stop.wait(SAMPLE_S):
            try:
                pids = json.loads((self.out / "processes.json").read_text())["pids"]
            except (OSError, ValueError, KeyError):
                continue
            total = 0
            for name, pid in pids.items():
                mem = _memory_kb(pid)
                if mem is not None:
                    total += mem[0]
                    self.rss_kb[name] = max(self.rss_kb.get(name, 0), mem[1])
            self.peak_pss_kb = max(self.peak_pss_kb, total)


def scale_run(case: str, steps: int) -> dict:
    """One ``testbed up`` of ``case`` under CPFL for ``steps`` steps: the figures of the docstring."""
    sc = parse_scenario({"name": f"bench_scale_{case}", "grid": {"case": case, "fault": next(iter(load_case(case).faults))},
                         "plant": {"horizon": steps * 0.01}, "deployment": {"default": "cpfl"}})
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        sampler = _Sampler(out)
        sampler.start()
        try:
            r = up(sc, out).checked()
        finally:
            sampler.stop.set()
            sampler.join()
        telemetry = json.loads((out / "telemetry.json").read_text())
        processes = json.loads((out / "processes.json").read_text())["pids"]
    sent = sum(v.get("sent", 0) for v in telemetry.values() if isinstance(v, dict))
    agents = [kb for name, kb in sampler.rss_kb.items() if name.startswith("agent/")]
    return {"case": case, "agents": len(sc.agents), "processes": len(processes), "startup_s": r.startup_s,
            "steps_per_s": r.steps_per_s, "messages_per_step": sent / steps,
            "peak_pss_mb": sampler.peak_pss_kb / 1024, "agent_rss_mb": statistics.median(agents) / 1024 if agents else None,
            "plant_rss_mb": sampler.rss_kb.get(PLANT, 0) / 1024}


def bench_scale(steps: int = 300, cases: tuple[str, ...] = CASES) -> dict:
    return {"steps": steps, "rows": [scale_run(c, steps) for c in cases]}


def results_text(r: dict) -> str:
    lines = [f"scale, testbed up, CPFL at every generator on the case's F1, {r['steps']} lockstep steps, one run each:",
             "| case | agents | processes | start-up s | steps/s | x real time | messages/step | peak PSS MB (all) "
             "| agent RSS MB | plant RSS MB |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in r["rows"]:
        rate = row["steps_per_s"] or 0.0
        lines.append(f"| {row['case']} | {row['agents']} | {row['processes']} | {row['startup_s']:.1f} | {rate:.0f} | "
                     f"{rate / 100:.2f} | {row['messages_per_step']:.0f} | {row['peak_pss_mb']:.0f} | "
                     f"{row['agent_rss_mb'] or 0:.0f} | {row['plant_rss_mb']:.0f} |")
    slow = [row["case"] for row in r["rows"] if (row["steps_per_s"] or 0) < 100]
    lines.append("below real time (100 steps/s) on this machine: " + (", ".join(slow) or "none"))
    return "\n".join(lines)
