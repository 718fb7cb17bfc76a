"""The collect phase: block and lockstep collection record the same samples; the block plant
waits for late agents and fails clearly on silent ones."""

import numpy as np
import pytest

from fedgrid.plant.roles.collect import BLOCK_STEPS, CollectPlantRole
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.shells.inprocess import run_phase

RAW = {"name": "collect", "grid": {"fault": "F2"}, "deployment": {"default": "nn"},
       "training": {"horizon": 12.0}, "runtime": {"step_deadline_s": 1.0, "start_timeout_s": 5.0}}


def datasets(collection, model):
    sc = parse_scenario({**RAW, "training": {**RAW["training"], "collection": collection}})
    roles, _ = run_phase(sc, "collect", model, wire=True)
    return {name: role.dataset() for name, role in roles.items() if name.startswith("agent/")}, roles["plant"]


def test_block_and_lockstep_collection_record_the_same_samples(model):
    block, block_plant = datasets("block", model)
    step, step_plant = datasets("lockstep", model)
    assert len(block) == 9
    for name in block:
        a, b = block[name], step[name]
        assert len(a) == len(b) == 1126
        for col in ("omega", "delta_dev", "rocof", "t", "p_a"):
            assert np.max(np.abs(getattr(a, col) - getattr(b, col))) <= 1e-12, (name, col)
    assert np.max(np.abs(block_plant.trajectory.delta - step_plant.trajectory.delta)) <= 1e-12


def ready_plant(model):
    sc = parse_scenario(RAW).training_scenario()
    plant = CollectPlantRole(sc, model, peers={"center", "agent/G2"})
    plant.start(0.0)
    plant.on_message("ctl/ready/center", Message("ready", "center", 1, None, None, {"role": "center"}), 0.0)
    first = plant.on_message("ctl/ready/agent/G2", Message("ready", "agent/G2", 1, None, None, {"role": "agent/G2"}), 0.0)
    return plant, first


def ack(plant, step, n, now):
    return plant.on_message("act/G2", Message("ack", "agent/G2", 1, step, None, {"gen": "G2", "n": n}), now)


def test_the_block_plant_waits_for_a_late_agent_instead_of_skipping(model):
    plant, first = ready_plant(model)
    assert [o.kind for o in first] == ["pdc_block"] + ["pmu_block"] * 9 and first[0].step == 0
    assert plant.on_timer(1.0) == [] and not plant.done  # late: an event, no new block
    assert any(e["kind"] == "ack_late" for e in plant.events)
    nxt = ack(plant, 0, 50, 1.5)  # the first block ends at the fault (step 50)
    assert nxt[0].kind == "grid" and nxt[1].step == 50
    assert BLOCK_STEPS == 250


def test_the_block_plant_fails_on_an_agent_that_stays_silent(model):
    plant, _ = ready_plant(model)
    for now in (1.0, 2.0, 3.0, 4.0):
        plant.on_timer(now)
    out = plant.on_timer(5.0)
    assert plant.done and plant.failure and "G2" in plant.failure
    assert out[0].kind == "end"


def test_a_dead_agent_is_not_waited_for(model):
    plant, _ = ready_plant(model)
    out = plant.on_peer("agent/G2", False, 0.5)
    assert plant.done and plant.failure is None  # nobody left to wait for: the stream runs out at once
    assert [o.kind for o in out].count("pdc_block") == len(plant.blocks) - 1 and out[-1].kind == "end"


@pytest.fixture(scope="module")
def model():
    from fedgrid.plant.model import GridModel

    return GridModel.ieee39()
