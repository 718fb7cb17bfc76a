"""The learned controller as data: its architecture, its parameters, and per-step inference.

A model is ``ModelSpec`` (layer widths, Chebyshev degree, RoCoF on/off, the fixed feature
scaling) plus parameters ``{"layers.<j>.coeffs": (in, out, degree + 1) float64}``, the
names and shapes of ``ChebyKAN.state_dict()``. ``model.npz`` stores both (``spec`` as JSON).
``LearnedPolicy.p_a_hat`` is the estimate ``Pa_hat`` (pu) from local measurements, computed
in float64 without torch (the same numbers in every shell).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numba import njit

from fedgrid.agents.features import FeatureScaling
from fedgrid.agents.initial_draws import normal_draws
from fedgrid.agents.model_set import ModelSet
from fedgrid.plant.atomic_file import atomic_path
from fedgrid.plant.portable_math import tanh


def layer_matrix(coeffs) -> np.ndarray:
    """A layer's ``(in, out, degree + 1)`` coefficients as the ``[(degree + 1) * in, out]``
    float64 matrix that multiplies the degree-major basis."""
    c = np.asarray(coeffs, dtype=np.float64)
    return np.ascontiguousarray(c.transpose(2, 0, 1).reshape(-1, c.shape[1]))


@njit(cache=True)
def _layer(h, mat):
    n_in = h.shape[1]
    degree = mat.shape[0] // n_in - 1
    out = np.zeros((h.shape[0], mat.shape[1]))
    for b in range(h.shape[0]):
        for i in range(n_in):
            u = tanh(h[b, i])  # portable (libm's tanh differs by CPU)
            t_prev, t_cur = 1.0, u
            for o in range(mat.shape[1]):
                out[b, o] += mat[i, o]
            for n in range(1, degree + 1):
                if n > 1:
                    t_prev, t_cur = t_cur, 2.0 * u * t_cur - t_prev
                row = n * n_in + i
                for o in range(mat.shape[1]):
                    out[b, o] += t_cur * mat[row, o]
    return out


def predict(mats: list, x) -> np.ndarray:
    """The network's output in float64 for ``x`` [in] or [n, in], given the layers'
    ``layer_matrix`` forms: the agents' per-step inference (a single-sample torch call costs
    ~0.5 ms; this a few us)."""
    h = np.ascontiguousarray(np.atleast_2d(np.asarray(x, dtype=np.float64)))
    for mat in mats:
        h = _layer(h, mat)
    return h


def warm_up() -> None:
    """Compile (or load from numba's cache) the inference kernel for the arrays it is called with."""
    predict([np.zeros((2 * 4, 2))], np.zeros(4))


@dataclass(frozen=True)
class ModelSpec:
    widths: tuple[int, ...] = (4, 32, 16, 1)
    degree: int = 4
    use_rocof: bool = True
    scaling: FeatureScaling = FeatureScaling()

    @classmethod
    def from_training(cls, training) -> ModelSpec:
        """From a scenario's ``TrainingSettings``."""
        return cls(tuple(training.widths), training.degree, training.rocof)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        return {f"layers.{j}.coeffs": (a, b, self.degree + 1)
                for j, (a, b) in enumerate(zip(self.widths[:-1], self.widths[1:]))}

    def to_dict(self) -> dict:
        return {"widths": list(self.widths), "degree": self.degree, "use_rocof": self.use_rocof,
                "scaling": asdict(self.scaling)}

    @classmethod
    def from_dict(cls, d: dict) -> ModelSpec:
        return cls(tuple(d["widths"]), int(d["degree"]), bool(d["use_rocof"]), FeatureScaling(**d["scaling"]))

    def check(self, params: dict[str, np.ndarray]) -> str | None:
        """None if ``params`` fit this architecture and are finite, else why not."""
        shapes = self.shapes()
        if params.keys() != shapes.keys():
            return f"parameter names {sorted(params)} do not match {sorted(shapes)}"
        for k, shape in shapes.items():
            if tuple(np.shape(params[k])) != shape:
                return f"{k} has shape {tuple(np.shape(params[k]))}, expected {shape}"
            if not np.all(np.isfinite(params[k])):
                return f"{k} has non-finite values"
        return None


def initial_params(spec: ModelSpec, seed: int) -> dict[str, np.ndarray]:
    """The model a training starts from: each layer's coefficients ``(in, out, degree + 1)``
    normal with std ``1 / (in (degree + 1))``, drawn layer after layer in C order from
    ``numpy.random.Generator(PCG64(seed))`` (``initial_draws.normal_draws``: the same bits
    on every CPU), rounded to float32 (the training's precision), held as float64."""
    rng = np.random.Generator(np.random.PCG64(seed))
    out = {}
    for name, shape in spec.shapes().items():
        z = normal_draws(rng, int(np.prod(shape))).reshape(shape)
        out[name] = (z * (1.0 / (shape[0] * shape[2]))).astype(np.float32).astype(np.float64)
    return out


def new_network(spec: ModelSpec, seed: int):
    """A torch ChebyKAN for ``spec`` holding ``initial_params(spec, seed)`` (for inspection
    and tests: training does not use torch)."""
    import torch

    from fedgrid.agents.chebykan import ChebyKAN

    with torch.random.fork_rng():  # its own init draws must not move torch's global generator
        net = ChebyKAN(list(spec.widths), spec.degree)
    net.load_state_dict({k: torch.as_tensor(v, dtype=torch.float32) for k, v in initial_params(spec, seed).items()})
    return net


class LearnedPolicy:
    """``Pa_hat`` from an agent's own measurements (raw units: rad/s, rad, rad/s^2, s)."""

    def __init__(self, spec: ModelSpec, params: dict[str, np.ndarray]):
        problem = spec.check(params)
        if problem:
            raise ValueError(problem)
        self.spec = spec
        self._mats = [layer_matrix(params[f"layers.{j}.coeffs"]) for j in range(len(spec.widths) - 1)]
        s = spec.scaling
        self._scale = (np.array([s.omega, s.delta_dev, s.rocof, s.t]) if spec.use_rocof
                       else np.array([s.omega, s.delta_dev, s.t]))
        self.p_a_hat(0.0, 0.0, 0.0, 0.0)  # compiles the kernel now, not in the first control step

    def p_a_hat(self, omega: float, delta_dev: float, rocof: float, t: float) -> float:
        """The estimated accelerating power, pu."""
        x = ([omega, delta_dev, rocof, t] if self.spec.use_rocof else [omega, delta_dev, t]) / self._scale
        return float(predict(self._mats, x)[0, 0]) * self.spec.scaling.p_a


MODEL_FORMAT = 2  # meta["format"] of model.npz: 2 = the numba training kernel; 1 (no "format") = torch training
MODEL_FORMATS = (1, 2)  # the formats that load: both hold the same parameters for inference


def params_sha256(params: dict[str, np.ndarray]) -> str:
    """sha256 of a model's parameters: names in order, each array's shape and float64 bytes
    (the model's identity; the ``.npz`` file's own bytes also hold zip timestamps)."""
    h = hashlib.sha256()
    for name in sorted(params):
        a = np.ascontiguousarray(params[name], dtype=np.float64)
        h.update(f"{name}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_model(path: Path, spec: ModelSpec, params: dict[str, np.ndarray], meta: dict | None = None,
               models: ModelSet | None = None) -> None:
    """``model.npz``, written atomically; its meta has ``format`` = ``MODEL_FORMAT``.
    ``models``: the federation's per-client models (``ModelSet``; ``params`` is then its
    global model); a set without them (and None) gives the single-model file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"p/{k}": np.asarray(v, dtype=np.float64) for k, v in params.items()}
    if models is not None and models.per_client:
        arrays.update(per_client_arrays(models))
    with atomic_path(path) as tmp:
        np.savez(tmp, __spec__=np.array(json.dumps(spec.to_dict())), __meta__=np.array(json.dumps({"format": MODEL_FORMAT, **(meta or {})})),
                 **arrays)


ASSIGN_KEY = "__assign__"  # JSON {client: index} of a file with per-client models


def per_client_arrays(models: ModelSet) -> dict[str, np.ndarray]:
    """The npz entries of the per-client models: ``__assign__`` (JSON {client: j}) and
    ``m/<j>/<param>`` float64 (shared by ``model.npz`` and the round checkpoint)."""
    out = {ASSIGN_KEY: np.array(json.dumps(models.assign))}  # in the set's order: a resumed run continues it
    for j, m in enumerate(models.models):
        out.update({f"m/{j}/{k}": np.asarray(v, dtype=np.float64) for k, v in m.items()})
    return out


def read_model_set(f, params: dict[str, np.ndarray]) -> ModelSet:
    """The ``ModelSet`` of the arrays ``f`` (an opened npz, ``np.load``, or a dict of its
    arrays) whose global model is ``params``."""
    if ASSIGN_KEY not in f:
        return ModelSet(params)
    assign = json.loads(str(f[ASSIGN_KEY]))
    n = 1 + max(assign.values(), default=-1)
    models = tuple({k[len(f"m/{j}/"):]: f[k] for k in f if k.startswith(f"m/{j}/")} for j in range(n))
    return ModelSet(params, models, {str(c): int(j) for c, j in assign.items()})


def load_model(path: Path) -> tuple[ModelSpec, dict[str, np.ndarray], dict]:
    """(spec, the global model, meta) of a ``model.npz``."""
    spec, models, meta = load_model_set(path)
    return spec, models.params, meta


def load_model_set(path: Path) -> tuple[ModelSpec, ModelSet, dict]:
    """(spec, every model: the global one and the per-client ones, meta) of a ``model.npz``;
    ValueError if any model does not fit the spec."""
    with np.load(path) as f:
        spec = ModelSpec.from_dict(json.loads(str(f["__spec__"])))
        meta = json.loads(str(f["__meta__"]))
        params = {k[2:]: f[k] for k in f.files if k.startswith("p/")}
        models = read_model_set(f, params)
    if meta.get("format", 1) not in MODEL_FORMATS:
        raise ValueError(f"{path}: model format {meta.get('format')!r}, this fedgrid reads {list(MODEL_FORMATS)}")
    problem = models.problem(spec.check, models.assign)
    if problem:
        raise ValueError(f"{path}: {problem}")
    return spec, models, meta
