"""What an experiment need not run again (``testbed.tools.experiment.reuse``): which scenarios
draw from their seed, the plan over an output directory, and the one-line mismatch."""

import json

import pytest

from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.tools.experiment import reuse
from tests.support import short_training, small_run


def _sc(raw: dict, seed: int = 0, name: str | None = None):
    return parse_scenario({**raw, "seed": seed, "name": name or f"{raw['name']}_s{seed}"})


LOSS = {"kind": "loss", "link": "G6<->center", "p": 0.3, "window": [1.0, 3.0]}
DOWN = {"kind": "link_down", "link": "G6<->center", "window": [1.0, 3.0]}


@pytest.mark.parametrize(("raw", "free"), [
    (small_run("cpfl"), True),
    (small_run("dpfl", deployment={"default": "dpfl"}), True),
    (small_run("down", network=[DOWN]), True),  # a link down at fixed times draws nothing
    (small_run("latency", network=[{"kind": "latency", "link": "G6<->center", "steps": 2}]), True),
    (small_run("lossy", network=[LOSS]), False),
    (small_run("jitter", network=[{"kind": "jitter", "link": "G6<->center", "steps": 2}]), False),
    (small_run("outage", outages=[{"process": "center", "action": "kill", "at": 1.0}]), False),
    (short_training("trained"), False),
])
def test_which_scenarios_draw_from_their_seed(raw, free):
    assert reuse.seed_free(_sc(raw)) is free
    keys = {reuse.same_key(_sc(raw, seed)) for seed in (0, 1, 5)}
    assert keys == ({reuse.same_key(_sc(raw))} if free else {None})


def test_two_laws_are_not_the_same_run():
    assert reuse.same_key(_sc(small_run("a"))) != reuse.same_key(_sc(small_run("a", deployment={"default": "dpfl"})))


def _finished(out, sc, row=None):
    d = out / sc.name
    d.mkdir(parents=True)
    (d / "metrics.json").write_text("{}")
    reuse.mark_done(d, sc, row or {"scenario": sc.name, "status": "ok", "average_stability_time_s": float("inf")})
    return d


def test_the_plan_keeps_finished_runs_removes_partial_ones_and_runs_each_same_run_once(tmp_path):
    lossy = [_sc(small_run("lossy", network=[LOSS]), s) for s in (0, 1)]
    clean = [_sc(small_run("clean"), s) for s in (0, 1)]
    _finished(tmp_path, lossy[0])
    (tmp_path / lossy[1].name).mkdir()
    (tmp_path / lossy[1].name / "partial.txt").write_text("killed here")
    plan = reuse.plan(tmp_path, lossy + clean)
    assert plan.kept == {"lossy_s0": {"scenario": "lossy_s0", "status": "ok", "average_stability_time_s": float("inf")}}
    assert plan.same_as == {"clean_s1": "clean_s0"}
    assert [sc.name for sc in plan.run] == ["lossy_s1", "clean_s0"]
    assert not (tmp_path / "lossy_s1").exists() and (tmp_path / "lossy_s0" / "metrics.json").exists()


@pytest.mark.parametrize("what", ["scenario", "code", "data"])
def test_a_finished_run_made_otherwise_is_one_line_naming_it_and_nothing_is_removed(tmp_path, what):
    sc = _sc(small_run("cpfl"))
    d = _finished(tmp_path, sc)
    done = json.loads((d / reuse.DONE_FILE).read_text())
    done[{"scenario": "scenario_sha256", "code": "code", "data": "data"}[what]] = "0" * 16
    (d / reuse.DONE_FILE).write_text(json.dumps(done))
    with pytest.raises(reuse.ResumeMismatch) as err:
        reuse.plan(tmp_path, [sc, _sc(small_run("other"))])
    [line] = str(err.value).splitlines()
    said = {"scenario": "its scenario differs", "code": "other code made it", "data": "the case's data files"}[what]
    assert line.startswith(f"{d}: a finished run that this experiment would not make: {said}"), line
    assert (d / reuse.DONE_FILE).exists()


def test_a_damaged_marker_is_a_partial_run(tmp_path):
    sc = _sc(small_run("cpfl"))
    d = _finished(tmp_path, sc)
    (d / reuse.DONE_FILE).write_text("{not json")
    plan = reuse.plan(tmp_path, [sc])
    assert plan.kept == {} and [s.name for s in plan.run] == ["cpfl_s0"] and not d.exists()
