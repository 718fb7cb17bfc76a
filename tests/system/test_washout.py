"""The teachers' options in the processes: the washout (plant.washout_s, plant.washout_omega_s),
where the plant (G1), the center (CPFL from the PDC frames) and the agents (DPFL) each lag
their own view, and the energy filter (plant.energy_filter), which each agent and the plant
(for G1) apply to their own set-points: ``testbed up``, ``testbed run`` and the reference loop
give the same run bit for bit."""

import numpy as np
import pytest

from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.scenario import parse_scenario
from tests.support import run_and_up, shipped

OPTIONS = {"washout": {"washout_s": 10.0, "washout_omega_s": 20.0}, "energy_filter": {"energy_filter": True}}


@pytest.mark.parametrize("option", list(OPTIONS))
def test_a_teachers_option_is_the_same_run_under_up_run_and_the_reference_loop(tmp_path, model, option):
    raw = shipped("f2_cpfl")
    raw["plant"] = {**raw.get("plant", {}), "horizon": 8.0, **OPTIONS[option]}
    raw["deployment"] = {"default": "cpfl", "G1": "cpfl", **{g: "dpfl" for g in ("G4", "G7", "G9")}}
    sc = parse_scenario(raw)
    run_and_up(sc, tmp_path)
    with np.load(tmp_path / "run" / "trajectory.npz") as run:
        ref = run_scenario(sc, model).trajectory  # one loop, the kernel's laws on the true state
        for key in ("delta", "omega", "p_u", "source"):
            assert np.array_equal(run[key], getattr(ref, key)), key
        paper = run_scenario(parse_scenario(shipped("f2_cpfl") | {"plant": {"horizon": 8.0}}), model).trajectory
        assert not np.array_equal(run["p_u"], paper.p_u)  # the option is in force
        assert np.array_equal(run["p_u"][:75], paper.p_u[:75])  # nothing before activation
