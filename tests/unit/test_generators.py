"""The generators, the agents and the reference machine come from the case and the scenario
(``grid.case``, ``grid.reference``), not from IEEE 39's numbering: a 3-machine case built
here runs through the roles, the wire format and the metrics, with G1 or another machine as
the reference."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from fedgrid.plant.model import GridModel
from fedgrid.plant.network import CaseError, load_case
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.protocol import kinds_for_topic
from fedgrid.testbed.contracts.scenario import ScenarioError, grid_model, load_scenario, parse_scenario
from fedgrid.testbed.runs.model_cache import key_material, model_key
from fedgrid.testbed.runs.run_metrics import run_metrics
from fedgrid.testbed.shells.inprocess import run_in_process
from fedgrid.testbed.shells.phase_roles import build_role, phase_roles
from fedgrid.testbed.tools.cli import main
from fedgrid.testbed.tools.monitor import MonitorState

# A 3-machine case in the format of plant/data/ieee39 (the WSCC 3-machine data, the three
# 230 kV load buses 4..6 in a ring): G1 at bus 1 (the power-flow slack), G2 at 2, G3 at 3,
# each behind its transformer. Its power flow converges in 4 iterations, and a bolted fault
# on bus 5 cleared by tripping 5-6 leaves every machine in step under CPFL, DPFL and none.
BUS = """bus_i,type,Pd,Qd,Gs,Bs,area,Vm,Va,baseKV,zone,Vmax,Vmin
1,3,0.0,0.0,0.0,0.0,1,1.04,0.0,230.0,1,1.1,0.9
2,2,0.0,0.0,0.0,0.0,1,1.025,0.0,230.0,1,1.1,0.9
3,2,0.0,0.0,0.0,0.0,1,1.025,0.0,230.0,1,1.1,0.9
4,1,90.0,30.0,0.0,0.0,1,1.0,0.0,230.0,1,1.1,0.9
5,1,125.0,50.0,0.0,0.0,1,1.0,0.0,230.0,1,1.1,0.9
6,1,100.0,35.0,0.0,0.0,1,1.0,0.0,230.0,1,1.1,0.9
"""
BRANCH = """fbus,tbus,r,x,b,rateA,rateB,rateC,ratio,angle,status,angmin,angmax
1,4,0.0,0.0576,0.0,250.0,250.0,250.0,1.0,0.0,1,-360.0,360.0
2,5,0.0,0.0625,0.0,250.0,250.0,250.0,1.0,0.0,1,-360.0,360.0
3,6,0.0,0.0586,0.0,250.0,250.0,250.0,1.0,0.0,1,-360.0,360.0
4,5,0.01,0.085,0.176,250.0,250.0,250.0,0.0,0.0,1,-360.0,360.0
5,6,0.032,0.161,0.306,250.0,250.0,250.0,0.0,0.0,1,-360.0,360.0
4,6,0.017,0.092,0.158,250.0,250.0,250.0,0.0,0.0,1,-360.0,360.0
"""
GEN = """bus,Pg,Qg,Qmax,Qmin,Vg,mBase,status,Pmax,Pmin
1,0.0,0.0,300.0,-300.0,1.04,100.0,1,250.0,10.0
2,163.0,0.0,300.0,-300.0,1.025,100.0,1,300.0,10.0
3,85.0,0.0,300.0,-300.0,1.025,100.0,1,270.0,10.0
"""
GEN_DYNAMICS = """gen,bus,H_s,xd_prime_pu
1,1,23.64,0.0608
2,2,6.4,0.1198
3,3,3.01,0.1813
"""
FAULT = {"bus": 5, "trip": [[5, 6]]}  # bolted, 0.5 s to 0.75 s


def write_case(folder: Path) -> Path:
    """The 3-machine case as CSV files in ``folder`` (created); returns it."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in (("bus.csv", BUS), ("branch.csv", BRANCH), ("gen.csv", GEN), ("gen_dynamics.csv", GEN_DYNAMICS),
                       ("baseMVA.txt", "100\n")):
        (folder / name).write_text(text)
    return folder


def small(case: Path, mode: str = "cpfl", reference: str | None = None, horizon: float = 10.0, **extra) -> dict:
    grid = {"case": str(case), "fault": FAULT, **({"reference": reference} if reference else {})}
    return {"name": f"three_{mode}", "plant": {"horizon": horizon, "metrics_window": horizon}, "grid": grid,
            "deployment": {"default": mode}, **extra}


@pytest.fixture(scope="module")
def case(tmp_path_factory) -> Path:
    return write_case(tmp_path_factory.mktemp("three") / "case")


def test_the_generators_come_from_the_case(case):
    c = load_case(case)
    assert c.gen_names == ("G1", "G2", "G3") and c.n_bus == 6
    sc = parse_scenario(small(case))
    assert (sc.generators, sc.reference, sc.agents, sc.reference_index) == (("G1", "G2", "G3"), "G1", ("G2", "G3"), 0)
    assert sc.case == str(case.resolve()) and sc.deployment == {"G1": "cpfl", "G2": "cpfl", "G3": "cpfl"}
    assert sc.machine_damping.shape == (3,) and sc.activation_step == 75
    assert phase_roles("execute", sc) == ("plant", "center", "aggregator", "agent/G2", "agent/G3")
    assert parse_scenario(sc.to_dict()) == sc  # what the child processes of testbed up load
    ieee = parse_scenario({"name": "x"})
    assert ieee.case == "ieee39" and ieee.reference == "G1" and len(ieee.generators) == 10 and ieee.agents[0] == "G2"


@pytest.mark.parametrize("mode", ["cpfl", "dpfl"])
def test_the_roles_on_three_machines_reproduce_the_reference_loop(case, mode):
    sc = parse_scenario(small(case, mode))
    model = grid_model(sc)
    ref = run_scenario(sc, model)
    plant = run_in_process(sc, model, wire=True)  # through the decoder, with the run's 3 generators
    for key in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(getattr(plant.trajectory, key), getattr(ref.trajectory, key)), key
    assert plant.trajectory.delta.shape == (1001, 3) and plant.trajectory.gens == ("G1", "G2", "G3")
    assert np.abs(plant.trajectory.omega[-1]).max() < 0.01  # the fault is cleared and every machine settles
    m = run_metrics(ref.trajectory.t, ref.trajectory.delta, ref.trajectory.omega, ref.trajectory.p_u, sc, model.case)
    assert list(m["generators"]) == ["G1", "G2", "G3"] and m["synchronous"]
    agents_mean = np.mean([m["generators"][g]["stability_time_s"] for g in ("G2", "G3")])  # not the reference G1
    assert m["average_stability_time_s"] == pytest.approx(agents_mean)


@pytest.mark.parametrize("reference,mode", [("G2", "cpfl"), ("G3", "dpfl")])
def test_another_reference_machine_is_driven_by_the_plant(case, reference, mode):
    """grid.reference other than G1: that machine has no agent (the plant actuates it, on the
    center's command under CPFL), every other one has; the run equals the reference loop."""
    sc = parse_scenario({**small(case, mode, reference), "deployment": {"default": mode, reference: "cpfl"}})
    assert sc.agents == tuple(g for g in ("G1", "G2", "G3") if g != reference)
    model = grid_model(sc)
    plant_role = build_role("plant", sc, model)
    assert plant_role.subscriptions == ("ctl/ready/**", "act/*", f"cmd/{reference}")
    assert plant_role.peers.expected == {"center", "aggregator", *(f"agent/{g}" for g in sc.agents)}
    with pytest.raises(ValueError):
        build_role(f"agent/{reference}", sc, model)
    plant = run_in_process(sc, model)
    ref = run_scenario(sc, model).trajectory
    for key in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(getattr(plant.trajectory, key), getattr(ref, key)), key
    i = sc.reference_index
    assert set(plant.trajectory.source[sc.activation_step:, i]) == {2}  # cpfl, from the center through the plant
    m = run_metrics(ref.t, ref.delta, ref.omega, ref.p_u, sc, model.case)
    assert m["generators"][reference]["pole_slips"] == 0 and f"delta_{reference}" in m["units"]["pole_slips"]


@pytest.mark.parametrize("what,raw,path", [
    ("a reference that is not a generator of the case", {"grid": {"reference": "G7"}}, "grid.reference"),
    ("the reference under nn", {"grid": {"reference": "G2"}, "training": {"fault": FAULT},
                                "deployment": {"G2": "nn"}}, "deployment.G2"),
    ("the reference as an FL client", {"grid": {"reference": "G2"}, "training": {"fault": FAULT},
                                       "federation": {"clients": ["G2", "G3"]}}, "federation.clients"),
    ("an outage of the reference's agent", {"grid": {"reference": "G3"},
                                            "outages": [{"process": "agent/G3", "action": "kill", "at": 1.0}]},
     "outages[0].process"),
    ("IEEE 39's G10 on three machines", {"deployment": {"G10": "dpfl"}}, "deployment.G10"),
    ("a library fault of IEEE 39", {"grid": {"fault": "F2"}}, "grid.fault.name"),
    ("the default training fault (F1, IEEE 39's)", {"training": {}}, "training.fault.name"),
])
def test_scenarios_of_the_case_are_checked_against_it(case, what, raw, path):
    base = small(case)
    merged = {**base, **{k: v for k, v in raw.items() if k != "grid"}, "grid": {**base["grid"], **raw.get("grid", {})}}
    with pytest.raises(ScenarioError) as err:
        parse_scenario(merged)
    assert any(p.path == path for p in err.value.problems), [str(p) for p in err.value.problems]


def test_a_relative_case_is_a_folder_next_to_the_scenario_file(case, tmp_path, monkeypatch):
    write_case(tmp_path / "grids" / "three")
    (tmp_path / "scenarios").mkdir()
    f = tmp_path / "scenarios" / "s.yaml"
    f.write_text(yaml.safe_dump({**small(case), "grid": {"case": "../grids/three", "fault": FAULT}}))
    monkeypatch.chdir(case.parent)  # anywhere else
    assert load_scenario(f).case == str((tmp_path / "grids" / "three").resolve())
    monkeypatch.chdir(tmp_path / "grids")  # parse_scenario without a file: the working directory
    here = parse_scenario({**small(case), "grid": {"case": "three", "fault": FAULT}})
    assert here.case == str((tmp_path / "grids" / "three").resolve())


def broken_cases(root: Path):
    yield "no such folder", root / "nowhere"
    yield "no gen_dynamics.csv", write_case(root / "missing")
    (root / "missing" / "gen_dynamics.csv").unlink()
    yield "a bus no table has", write_case(root / "badbus")
    (root / "badbus" / "branch.csv").write_text(BRANCH + "5,9,0.01,0.1,0.0,250.0,250.0,250.0,0.0,0.0,1,-360.0,360.0\n")
    yield "no convergence", write_case(root / "heavy")
    (root / "heavy" / "bus.csv").write_text(BUS.replace("5,1,125.0,50.0", "5,1,12500.0,5000.0"))
    yield "not a number", write_case(root / "text")
    (root / "text" / "gen.csv").write_text(GEN.replace("163.0", "lots"))


def test_a_wrong_case_is_one_validation_line_with_the_field_path(case, tmp_path, capsys):
    for what, folder in list(broken_cases(tmp_path)):
        f = tmp_path / f"{folder.name}.yaml"
        f.write_text(yaml.safe_dump(small(folder, "dpfl")))
        assert main(["validate", str(f)]) == 2, what
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"{f}: grid.case: expected "), (what, lines)
    with pytest.raises(CaseError):
        load_case(tmp_path / "nowhere")
    f = tmp_path / "good.yaml"
    f.write_text(yaml.safe_dump(small(case)))
    assert main(["validate", str(f)]) == 0


def test_the_wire_checks_generator_arrays_against_the_run(case):
    three = ("G1", "G2", "G3")
    body = {"delta": np.zeros(3), "omega": np.zeros(3), "valid": np.ones(3, np.uint8), "age": np.zeros(3, np.int64),
            "topo": 0}
    payload = wire.encode("pdc", "plant", 1, 3, 0.03, body)
    assert wire.decode(payload, kinds_for_topic("pdc"), three).body["delta"].shape == (3,)
    assert wire.decode(payload).body["valid"].shape == (3,)  # no run at hand: any one length
    with pytest.raises(wire.DecodeError) as e:
        wire.decode(payload, kinds_for_topic("pdc"), tuple(f"G{i}" for i in range(1, 11)))
    assert e.value.reason == "bad_array"
    with pytest.raises(wire.DecodeError) as e:
        wire.decode(wire.encode("pdc", "plant", 1, 3, 0.03, {**body, "age": np.zeros(10, np.int64)}))
    assert e.value.reason == "bad_array"  # lengths that disagree within one message
    act = wire.encode("act", "agent/G7", 1, 3, 0.03, {"gen": "G7", "p_u": 0.0, "source": "dpfl"})
    assert wire.decode(act).body["gen"] == "G7"
    with pytest.raises(wire.DecodeError) as e:
        wire.decode(act, kinds_for_topic("act/G7"), three)
    assert e.value.reason == "bad_value"
    # a frame of another length that got through a decoder without the run's generators: the role drops it
    sc = parse_scenario(small(case))
    center = build_role("center", sc, grid_model(sc))
    ten = {k: (np.zeros(10, v.dtype) if isinstance(v, np.ndarray) else v) for k, v in body.items()}
    assert center.handle("pdc", wire.decode(wire.encode("pdc", "plant", 1, 0, 0.0, ten)), 0.0) == []
    assert center.rejected == 1


def test_the_model_cache_hashes_the_scenario_case_files(case, tmp_path):
    sc = parse_scenario(small(case, "nn", training={"fault": FAULT, "horizon": 5.0}))
    assert sorted(key_material(sc)["data"]) == ["baseMVA.txt", "branch.csv", "bus.csv", "gen.csv", "gen_dynamics.csv"]
    ieee = parse_scenario({"name": "x", "training": {}, "deployment": {"default": "nn"}})
    assert key_material(ieee)["data"] != key_material(sc)["data"]
    other = write_case(tmp_path / "other")
    (other / "gen_dynamics.csv").write_text(GEN_DYNAMICS.replace("6.4", "6.5"))
    changed = parse_scenario(small(other, "nn", training={"fault": FAULT, "horizon": 5.0}))
    assert model_key(changed) != model_key(sc)
    assert sc.federation.clients == ("G2", "G3") and sc.federation.min_participants == 2


def test_the_monitor_takes_the_generators_from_the_plant_telemetry():
    st = MonitorState("r")
    st.on_event("phase", "execute", None)
    st.on_telemetry("plant", {"state": "stepping", "reference": "G2", "w:G1": 0.1, "w:G2": 0.2, "w:G3": 0.3,
                              "src:G1": "dpfl", "src:G2": "cpfl", "src:G3": "dpfl"})
    assert st.generators == ("G1", "G2", "G3") and st.reference == "G2"
    st.on_alive("agent/G1", True)
    assert st.source("G2") == "CPFL" and st.source("G3") == "offline" and st.source("G1") == "DPFL"
    given = MonitorState("r", generators=("G1", "G2", "G3"), reference="G1")
    given.on_telemetry("plant", {"w:G9": 1.0})
    assert given.generators == ("G1", "G2", "G3")
    assert json.dumps(sorted(given.trend)) == '["G1", "G2", "G3"]'


def test_a_model_of_another_case_is_refused(case):
    sc = parse_scenario(small(case))
    with pytest.raises(ValueError, match="generators"):
        build_role("plant", sc, GridModel.ieee39())
