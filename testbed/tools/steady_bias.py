"""Where a learned controller's steady ESS set-point comes from: read one finished run
directory (a learned execution with its ``model.npz`` and ``training/``) and print, per agent,

- the execution at rest: the set-point ``P_u`` (pu) and ``delta - delta*`` (rad) at the end;
- the model there: ``Pa_hat(0, delta - delta*, 0, t_end)`` (pu), its slope in ``t`` (pu per
  100 s) and in ``delta - delta*`` (pu/rad), and ``Pa_hat(0, 0, 0, t)`` at t = 1, 300, 1000 s;
- the training data near rest (the last ``REST_S`` of each training run): the label
  ``P_a`` (what CPFL commanded there: ``P_u = -P_a``), ``delta - delta*``, the model's output
  on those samples, and the share of the agent's samples after it settled for good
  (``|omega| <= stability band``).

``python -m fedgrid.testbed.tools.steady_bias RUN_DIR [RUN_DIR ...]``. Units: pu on 100 MVA,
rad, s. The learned law at rest is ``P_u = -(Pa_hat - P_d)`` with ``P_d = -beta (delta -
delta*)`` (omega = 0), so ``P_u = -Pa_hat - beta (delta - delta*)``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fedgrid.agents.balance import run_starts
from fedgrid.agents.features import LocalData
from fedgrid.agents.policy import LearnedPolicy, load_model
from fedgrid.testbed.contracts.rundir import MODEL_FILE, SCENARIO_FILE, data_path, read_trajectory
from fedgrid.testbed.contracts.scenario import load_scenario

REST_S = 100.0  # s: the end of each training run taken as "at rest"
T_PROBES = (1.0, 300.0, 1000.0)  # s: where Pa_hat(0, 0, 0, t) is shown


@dataclass(frozen=True)
class AgentAtRest:
    gen: str
    p_u: float  # pu, the execution's last set-point
    delta_dev: float  # rad, the execution's last delta - delta*
    p_a_hat: float  # pu, the model at (0, delta_dev, 0, t_end)
    slope_t: float  # pu per 100 s, d Pa_hat / dt there
    slope_delta: float  # pu/rad, d Pa_hat / d(delta - delta*) there
    at_zero: tuple[float, ...]  # pu, Pa_hat(0, 0, 0, t) for T_PROBES
    label_rest: float  # pu, mean training label over the last REST_S of each run
    delta_dev_rest: float  # rad, mean training delta - delta* there
    fit_rest: float  # pu, mean model output on those samples
    settled_share: float  # share of the agent's training samples after it settled for good


def settled_share(data: LocalData, band: float) -> float:
    """The share of samples that come after the last one with ``|omega| > band``, per run."""
    starts = np.append(run_starts(data.t), len(data))
    settled = 0
    for a, b in zip(starts[:-1], starts[1:]):
        out = np.flatnonzero(np.abs(data.omega[a:b]) > band)
        settled += (b - a) - (out[-1] + 1 if len(out) else 0)
    return settled / len(data)


def analyse(run_dir: Path) -> tuple[list[AgentAtRest], float]:
    """Every agent at rest in ``run_dir``, and the execution's end time (s)."""
    run_dir = Path(run_dir)
    sc = load_scenario(run_dir / SCENARIO_FILE)
    policy = LearnedPolicy(*load_model(run_dir / MODEL_FILE)[:2])
    traj = read_trajectory(run_dir)
    k_act, t_end = sc.activation_step, float(traj["t"][-1])
    rows = []
    for i, g in enumerate(sc.generators):
        if g == sc.reference:
            continue
        dd = float(traj["delta"][-1, i] - traj["delta"][k_act, i])
        at = policy.p_a_hat(0.0, dd, 0.0, t_end)
        slope_t = policy.p_a_hat(0.0, dd, 0.0, t_end + 50.0) - policy.p_a_hat(0.0, dd, 0.0, t_end - 50.0)
        slope_d = (policy.p_a_hat(0.0, dd + 0.05, 0.0, t_end) - policy.p_a_hat(0.0, dd - 0.05, 0.0, t_end)) / 0.1
        data = LocalData.load(data_path(run_dir, g))
        starts = np.append(run_starts(data.t), len(data))
        rest = np.concatenate([np.arange(a, b)[data.t[a:b] > data.t[b - 1] - REST_S]
                               for a, b in zip(starts[:-1], starts[1:])])
        fit = np.mean([policy.p_a_hat(data.omega[j], data.delta_dev[j], data.rocof[j], data.t[j]) for j in rest[::20]])
        rows.append(AgentAtRest(g, float(traj["p_u"][-1, i]), dd, at, slope_t, slope_d,
                                tuple(policy.p_a_hat(0.0, 0.0, 0.0, t) for t in T_PROBES),
                                float(np.mean(data.p_a[rest])), float(np.mean(data.delta_dev[rest])), float(fit),
                                settled_share(data, sc.plant.stability_band)))
    return rows, t_end


def table(run_dir: Path) -> str:
    rows, t_end = analyse(run_dir)
    probes = ", ".join(f"{t:g}" for t in T_PROBES)
    lines = [f"{run_dir}: at rest (t = {t_end:g} s of the execution; training: last {REST_S:g} s of each run)", "",
             f"| agent | P_u end pu | delta-delta* end rad | Pa_hat there pu | dPa_hat/dt pu/100 s | dPa_hat/d(delta-delta*) "
             f"pu/rad | Pa_hat(0,0,0,t) t = {probes} s | training label at rest pu | training delta-delta* at rest rad "
             "| model on those samples pu | settled share of the data |",
             "| --- | " + " | ".join(["---"] * 10) + " |"]
    for r in rows:
        lines.append(f"| {r.gen} | {r.p_u:+.3f} | {r.delta_dev:+.3f} | {r.p_a_hat:+.3f} | {r.slope_t:+.4f} | "
                     f"{r.slope_delta:+.3f} | " + " / ".join(f"{v:+.3f}" for v in r.at_zero)
                     + f" | {r.label_rest:+.3f} | {r.delta_dev_rest:+.4f} | {r.fit_rest:+.3f} | {r.settled_share:.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m fedgrid.testbed.tools.steady_bias",
                                description="a learned execution's steady ESS set-points and where they come from")
    p.add_argument("run_dirs", nargs="+", type=Path)
    args = p.parse_args(argv)
    for d in args.run_dirs:
        try:
            print(table(d) + "\n")
        except (OSError, ValueError, KeyError) as exc:
            print(f"{d}: not a finished learned run with its training data ({exc})", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
