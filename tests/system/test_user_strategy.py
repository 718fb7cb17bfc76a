"""A user's own aggregation strategy, named as ``module:Class`` in a scenario, under
``testbed run`` (one process) and ``testbed up`` (the aggregator in its own process)."""

import json

import numpy as np

from fedgrid.agents.policy import load_model
from fedgrid.server.strategies import REGISTRY, Context, Param, Strategy
from tests.support import ROOT, run_cli, write_scenario

CLIENTS = ["G2", "G4", "G6", "G9"]


class CappedInertia(Strategy):
    """IIWFedAvg with no weight above ``cap`` before renormalizing (a test strategy)."""

    name = "capped_inertia"
    summary = "inertia weights capped at cap, renormalized"
    parameters = {"cap": Param(0.5, "", "the largest weight before renormalizing", lo=0.0)}

    def __init__(self, inertia_s: dict[str, float], cap: float):
        self.inertia_s, self.cap = dict(inertia_s), cap

    @classmethod
    def from_context(cls, context: Context, cap: float) -> "CappedInertia":
        return cls({g: context.inertia_s[g] for g in context.clients}, cap)

    def weights(self, updates):
        total = sum(self.inertia_s[u.client] for u in updates)
        capped = {u.client: min(self.cap, self.inertia_s[u.client] / total) for u in updates}
        norm = sum(capped.values())
        return {g: w / norm for g, w in capped.items()}


def expected_weights(inertia: dict[str, float], clients, cap: float) -> dict[str, float]:
    total = sum(inertia[g] for g in clients)
    capped = {g: min(cap, inertia[g] / total) for g in clients}
    return {g: w / sum(capped.values()) for g, w in capped.items()}


def test_a_user_strategy_runs_under_run_and_up_with_its_parameter(tmp_path):
    raw = {"name": "user_strategy", "seed": 3, "plant": {"horizon": 2.0}, "grid": {"fault": "F2"},
           "deployment": {"default": "nn"},
           "training": {"horizon": 5.0, "hidden": [4], "degree": 3, "batch_size": 64},
           "federation": {"strategy": f"{__name__}:CappedInertia", "strategy_params": {"cap": 0.25},
                          "rounds": 2, "clients": CLIENTS}}
    f = write_scenario(tmp_path / "user.yaml", raw)
    assert run_cli("validate", str(f), cwd=ROOT).returncode == 0
    r = run_cli("run", str(f), "--out", str(tmp_path / "run"), cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    u = run_cli("up", str(f), "--out", str(tmp_path / "up"), "--retrain", cwd=ROOT, timeout=600)
    assert u.returncode == 0, u.stdout[-2000:] + u.stderr[-2000:]
    from fedgrid.plant.network import load_ieee39

    case = load_ieee39()
    inertia = {g: float(h) for g, h in zip(case.gen_names, case.inertia_s)}
    want = expected_weights(inertia, CLIENTS, 0.25)
    assert max(want.values()) < max(inertia[g] for g in CLIENTS) / sum(inertia[g] for g in CLIENTS)  # the cap bites
    for out in ("run", "up"):
        rows = [json.loads(line) for line in (tmp_path / out / "fl_rounds.jsonl").read_text().splitlines()]
        assert [r["round"] for r in rows] == [1, 2]
        for row in rows:
            assert row["participants"] == CLIENTS
            assert all(abs(row["weights"][g] - want[g]) < 1e-12 for g in CLIENTS), row["weights"]
        assert load_model(tmp_path / out / "model.npz")[2]["strategy"] == "capped_inertia"
    a, b = load_model(tmp_path / "run" / "model.npz")[1], load_model(tmp_path / "up" / "model.npz")[1]
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_a_bad_user_strategy_or_parameter_is_one_line_per_problem(tmp_path):
    base = {"name": "u", "training": {}, "deployment": {"default": "nn"}}
    cases = [({"strategy": "no_such_module:X"}, "federation.strategy: expected an importable module:Class"),
             ({"strategy": "json:dumps"}, "federation.strategy: expected a subclass of fedgrid.server.strategies.Strategy"),
             ({"strategy": "geometric_median"}, f"federation.strategy: expected one of {', '.join(REGISTRY)}, or module:Class"),
             ({"strategy": f"{__name__}:CappedInertia", "strategy_params": {"cap": -1}},
              "federation.strategy_params.cap: expected a number >= 0"),
             ({"strategy_params": {"cap": 0.3}}, "federation.strategy_params.cap: expected a parameter of IIWFedAvg (known: none)")]
    for i, (fed, line) in enumerate(cases):
        f = write_scenario(tmp_path / f"bad{i}.yaml", {**base, "federation": fed})
        r = run_cli("validate", str(f), cwd=ROOT)
        assert r.returncode == 2 and line in r.stderr, (fed, r.stderr)
        assert "Traceback" not in r.stderr
