"""What the adversaries of a run did (``metrics.json``'s ``adversaries``), against the
scenario's ground truth.

- ``detection`` (training attacks): per round, the liars (the scenario says who lies in
  which round) against the participants the strategy ``excluded`` (``fl_rounds.jsonl``):
  true positives (liars excluded), false positives (honest clients excluded), false
  negatives (liars kept); the totals, and precision and recall over the rounds (None where
  undefined). A rule that excludes nobody (FedAvg, IIWFedAvg, the coordinate-wise rules)
  has recall 0: its defence, if any, is in what it does with the values, not in exclusion.
- ``model_distance``: ``||theta - theta_clean|| / ||theta_clean||`` over every parameter of
  the global model, against the model the same scenario trains without its training
  attacks, when that one is in the model cache (else None: train the clean scenario first;
  an experiment lists its clean cells first).
- ``attacked``: per generator whose host lies at run time, its ESS energy (pu s), its peak
  set-point (pu) and its pole slips.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from fedgrid.agents.policy import load_model
from fedgrid.testbed.contracts.adversaries import TRAINING, attackers_in_round
from fedgrid.testbed.contracts.rundir import MODEL_FILE
from fedgrid.testbed.contracts.scenario import Scenario
from fedgrid.testbed.runs import model_cache


def detection(scenario: Scenario, rounds: list[dict]) -> dict:
    per_round, tp, fp, fn = [], 0, 0, 0
    for rec in rounds:
        liars = attackers_in_round(scenario.adversaries, rec["round"]) & set(rec["participants"])
        excluded = set(rec.get("excluded", []))
        t, f, n = len(liars & excluded), len(excluded - liars), len(liars - excluded)
        tp, fp, fn = tp + t, fp + f, fn + n
        per_round.append({"round": rec["round"], "liars": sorted(liars), "excluded": sorted(excluded),
                          "true_positives": t, "false_positives": f, "false_negatives": n})
    return {"true_positives": tp, "false_positives": fp, "false_negatives": fn,
            "precision": tp / (tp + fp) if tp + fp else None, "recall": tp / (tp + fn) if tp + fn else None,
            "rounds": per_round}


def clean_model(scenario: Scenario, cache: Path) -> Path | None:
    """The cached model of ``scenario`` without its training attacks, or None."""
    clean = replace(scenario, adversaries=tuple(a for a in scenario.adversaries if a.stage != TRAINING))
    found = model_cache.lookup(cache, clean)
    return None if found is None else found / MODEL_FILE


def model_distance(model: Path, clean: Path) -> float:
    _, a, _ = load_model(model)
    _, b, _ = load_model(clean)
    diff = np.sqrt(sum(float(np.sum((a[k] - b[k]) ** 2)) for k in b))
    return diff / np.sqrt(sum(float(np.sum(b[k] ** 2)) for k in b))


def adversary_metrics(scenario: Scenario, run_dir: Path, metrics: dict, rounds: list[dict] | None,
                      cache: Path | None = None) -> dict:
    out: dict = {"attacks": [a.describe() for a in scenario.adversaries]}
    if any(a.stage == TRAINING for a in scenario.adversaries):
        out["detection"] = detection(scenario, rounds or [])
        model = Path(run_dir) / MODEL_FILE
        clean = clean_model(scenario, cache or model_cache.cache_root(run_dir))
        out["model_distance"] = model_distance(model, clean) if clean is not None and model.exists() else None
    liars = sorted({g for a in scenario.adversaries if a.stage != TRAINING for g in a.gens},
                   key=scenario.generators.index)
    out["attacked"] = {g: {k: metrics["generators"][g][k] for k in ("ess_energy_pu_s", "ess_peak_pu", "pole_slips")}
                       for g in liars}
    return out
