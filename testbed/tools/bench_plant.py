"""Benchmarks (``testbed bench ...``): speed as goals to watch, not timed tests."""

from __future__ import annotations

import statistics
import time

from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.scenario import grid_model, parse_scenario


def bench_plant(repeats: int = 5, horizon: float = 300.0) -> dict:
    """Simulated seconds per wall second of F2 under CPFL, in process (model set-up included:
    power flow, initialisation, Kron reductions)."""
    scenario = parse_scenario({"name": "bench_f2_cpfl", "plant": {"horizon": horizon},
                               "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}})
    run_scenario(scenario)  # warm-up: loads the compiled kernels
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_scenario(scenario, grid_model(scenario))
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    return {"simulated_s": horizon, "steps": scenario.plant.n_steps, "runs": repeats,
            "wall_s_median": wall, "wall_s_all": walls, "realtime_factor": horizon / wall,
            "us_per_step": 1e6 * wall / scenario.plant.n_steps}
