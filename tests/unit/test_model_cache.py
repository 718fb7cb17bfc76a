"""The model cache cannot go stale: its key holds the code that makes a model, a miss says in
one line what changed, and old entries are listed and pruned (`testbed cache`)."""

import json
import shutil
from pathlib import Path

import pytest

from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.runs import code_fingerprint, model_cache
from fedgrid.testbed.runs.code_fingerprint import MODEL_ROOTS, RUN_ROOTS, code_modules, fingerprint
from fedgrid.testbed.tools.cli import main as cli
from tests.support import short_training

SMALL = short_training()


def _fake_run(d: Path) -> Path:
    """A run directory holding the files the cache keeps (their content is not read)."""
    d.mkdir(parents=True)
    for f in model_cache.CACHED_FILES:
        (d / f).write_text(f"{f} of {d.name}\n")
    return d


@pytest.fixture()
def cache_root(tmp_path) -> Path:
    root = tmp_path / "cache" / "models"
    model_cache.store(root, _fake_run(tmp_path / "a"), parse_scenario(SMALL))
    return root


@pytest.fixture()
def edited_strategy(tmp_path, monkeypatch):
    """``server/`` copied into a temporary folder with one line added to
    ``strategies/iiwfedavg.py``, and the fingerprint reading fedgrid.server from there."""
    real = code_fingerprint._package_dir("fedgrid.server")
    copy = tmp_path / "server_copy"
    shutil.copytree(real, copy, ignore=shutil.ignore_patterns("__pycache__"))
    source = copy / "strategies" / "iiwfedavg.py"
    source.write_text(source.read_text() + "\n# an edit that may change what the strategy computes\n")
    original = code_fingerprint._package_dir

    def package_dir(top):
        return copy if top == "fedgrid.server" else original(top)

    monkeypatch.setattr(code_fingerprint, "_package_dir", package_dir)
    code_modules.cache_clear()
    yield
    code_modules.cache_clear()


def test_the_fingerprint_covers_the_training_code_and_not_the_tools():
    modules = code_modules(MODEL_ROOTS)
    for name in ("fedgrid.server.strategies.iiwfedavg", "fedgrid.server.rounds", "fedgrid.agents.training",
                 "fedgrid.agents.train_kernel", "fedgrid.agents.features", "fedgrid.agents.targets",
                 "fedgrid.agents.roles.recording", "fedgrid.server.roles.center", "fedgrid.plant.dynamics",
                 "fedgrid.plant.laws", "fedgrid.testbed.contracts.scenario.schema"):
        assert name in modules, name
    assert not any(n.startswith("fedgrid.testbed.tools") for n in modules)  # the monitor, the report, the CLI
    assert set(modules) <= set(code_modules(RUN_ROOTS)) and "fedgrid.testbed.runs.run_metrics" in code_modules(RUN_ROOTS)
    assert model_cache.key_material(parse_scenario(SMALL))["code"] == modules
    assert len(fingerprint(modules)) == 16 and fingerprint(modules) == fingerprint(dict(reversed(modules.items())))


def test_an_edited_strategy_misses_the_cache_with_a_one_line_reason(cache_root, edited_strategy):
    sc = parse_scenario(SMALL)
    assert model_cache.lookup(cache_root, sc) is None
    reason = model_cache.miss_reason(cache_root, sc)
    assert "\n" not in reason
    assert reason.startswith("the code changed (server/strategies/iiwfedavg.py) since the nearest entry "), reason
    assert "(small_fl, " in reason


def test_the_same_code_and_scenario_find_the_entry_with_its_provenance(cache_root):
    sc = parse_scenario(SMALL)
    found = model_cache.lookup(cache_root, sc)
    assert found is not None and found.name == model_cache.model_key(sc)
    key = json.loads((found / model_cache.KEY_FILE).read_text())
    made = json.loads((found / model_cache.PROVENANCE_FILE).read_text())
    assert key["code"] == code_modules(MODEL_ROOTS) and "format" not in key
    assert made["scenario"] == "small_fl" and made["code_fingerprint"] == fingerprint(code_modules(MODEL_ROOTS))
    assert made["fedgrid"]["version"] and made["stored"]


@pytest.mark.parametrize(("change", "said"), [
    ({"federation": {**SMALL["federation"], "rounds": 3}}, 'federation.rounds 2 -> 3'),
    ({"seed": 7}, "seed 0 -> 7"),
    ({"training": {**SMALL["training"], "epochs": 3}}, "training.epochs 2 -> 3"),
])
def test_a_changed_setting_is_named_in_the_miss(cache_root, change, said):
    reason = model_cache.miss_reason(cache_root, parse_scenario({**SMALL, **change}))
    assert reason.startswith(said + " since the nearest entry "), reason


def test_an_empty_cache_says_so(tmp_path):
    assert model_cache.miss_reason(tmp_path / "none", parse_scenario(SMALL)) == f"no model in the cache ({tmp_path / 'none'})"


def test_cache_list_and_prune(cache_root, tmp_path, capsys, monkeypatch):
    other = parse_scenario({**SMALL, "name": "other", "seed": 3})
    model_cache.store(cache_root, _fake_run(tmp_path / "b"), other)
    (cache_root / "deadbeefdeadbeef").mkdir()  # an entry without its files (e.g. from a crashed copy)
    assert cli(["cache", "list", "--cache", str(cache_root)]) == 0
    listed = capsys.readouterr().out
    assert model_cache.model_key(other) in listed and "small_fl" in listed and "other" in listed
    assert "incomplete" in listed and listed.count("current") == 2
    # the code moves on: both entries are stale now
    monkeypatch.setattr(model_cache, "code_modules", lambda roots: {"fedgrid.plant.dynamics": "0" * 16})
    assert cli(["cache", "prune", "--cache", str(cache_root)]) == 0
    pruned = capsys.readouterr().out
    assert pruned.count("removed ") == 3 and not any(cache_root.iterdir())


def test_prune_keeps_current_entries_unless_all(cache_root, capsys):
    assert cli(["cache", "prune", "--cache", str(cache_root)]) == 0
    assert "nothing to prune" in capsys.readouterr().out and len(model_cache.entries(cache_root)) == 1
    assert cli(["cache", "prune", "--all", "--cache", str(cache_root)]) == 0
    assert model_cache.entries(cache_root) == []
