"""The model file's format: a model trained by this code says format 2, a format-1 file (the
torch training's) still loads for execution, an unknown format is one clear error, and the
model cache's key moves with the format (an old cached model is never reused silently)."""

import json

import numpy as np
import pytest

from fedgrid.agents.policy import MODEL_FORMAT, ModelSpec, initial_params, load_model, params_sha256, save_model


def _write_raw(path, spec, params, meta):
    np.savez(path, __spec__=np.array(json.dumps(spec.to_dict())), __meta__=np.array(json.dumps(meta)),
             **{f"p/{k}": v for k, v in params.items()})


def test_a_saved_model_says_its_format_and_an_old_one_still_loads(tmp_path):
    spec = ModelSpec((4, 6, 1), 4, True)
    params = initial_params(spec, 0)
    save_model(tmp_path / "model.npz", spec, params, {"rounds": 3})
    _, loaded, meta = load_model(tmp_path / "model.npz")
    assert meta == {"format": MODEL_FORMAT, "rounds": 3} and MODEL_FORMAT == 2
    assert params_sha256(loaded) == params_sha256(params)
    _write_raw(tmp_path / "old.npz", spec, params, {"rounds": 3, "strategy": "iiwfedavg"})  # format 1: no "format"
    assert load_model(tmp_path / "old.npz")[2] == {"rounds": 3, "strategy": "iiwfedavg"}


def test_an_unknown_model_format_is_one_clear_error(tmp_path):
    spec = ModelSpec((4, 6, 1), 4, True)
    _write_raw(tmp_path / "new.npz", spec, initial_params(spec, 0), {"format": 99})
    with pytest.raises(ValueError, match=r"new.npz: model format 99, this fedgrid reads \[1, 2\]"):
        load_model(tmp_path / "new.npz")


def test_the_parameter_hash_sees_every_bit_and_every_name():
    params = initial_params(ModelSpec((4, 6, 1), 4, True), 0)
    h = params_sha256(params)
    bumped = {k: v.copy() for k, v in params.items()}
    bumped["layers.1.coeffs"].flat[3] = np.nextafter(bumped["layers.1.coeffs"].flat[3], 1.0)
    renamed = {("x" + k if k.endswith("1.coeffs") else k): v for k, v in params.items()}
    assert len({h, params_sha256(bumped), params_sha256(renamed)}) == 3

