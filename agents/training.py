"""Local learning of an agent: MSE training with Adam, optionally FedProx, in the
bit-reproducible kernel of ``agents.train_kernel`` (no torch), and the parameter maps that
travel to the aggregator (``get_params``/``set_params`` convert a torch ``ChebyKAN``'s).
Features and data: ``agents.features``."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from fedgrid.agents.balance import balanced_index
from fedgrid.agents.features import FeatureScaling, LocalData, features  # noqa: F401 (re-exported)
from fedgrid.agents.policy import ModelSpec, layer_matrix
from fedgrid.agents.targets import with_target
from fedgrid.agents.train_kernel import train_batches


@dataclass(frozen=True)
class TrainSettings:
    epochs: int = 1  # the scenario default (training.epochs); roles always pass the scenario value
    batch_size: int = 256
    learning_rate: float = 1e-3
    fedprox_mu: float = 0.0  # weight of (mu/2) ||theta - theta_global||^2; 0 = plain FedAvg local step


def get_params(model) -> dict[str, np.ndarray]:
    return {k: np.array(v.detach().cpu().numpy(), dtype=np.float64, order="C") for k, v in model.state_dict().items()}  # a copy


def set_params(model, params: dict[str, np.ndarray]) -> None:
    import torch

    state = model.state_dict()
    if params.keys() != state.keys():
        raise ValueError("parameter names do not match the model")
    for k, v in params.items():
        if tuple(v.shape) != tuple(state[k].shape) or not np.all(np.isfinite(v)):
            raise ValueError(f"parameter {k}: wrong shape or non-finite values")
    model.load_state_dict({k: torch.as_tensor(v, dtype=state[k].dtype) for k, v in params.items()})


def fit_arrays(data: LocalData, target: str, balance, spec: ModelSpec) -> tuple[np.ndarray, np.ndarray]:
    """The features and labels a client's local training fits from its recording ``data``:
    the labels of ``target`` (``agents.targets``), the rows ``balance`` keeps if it is set
    (``agents.balance``: the transient whole, the settled tail subsampled), the features of
    ``spec`` (RoCoF or not, its scaling)."""
    data = with_target(data, target)
    if balance is not None:
        data = data.subset(balanced_index(data.t, balance))
    return data.xy(spec.use_rocof, spec.scaling)


def warm_up() -> None:
    """Compile (or load from numba's cache) the training kernel: one Adam step on a tiny
    network, so that the first round's training does not pay for it."""
    train_params((2, 2, 1), 2, {"layers.0.coeffs": np.zeros((2, 2, 3)), "layers.1.coeffs": np.zeros((2, 1, 3))},
                 np.zeros((4, 2)), np.zeros(4), TrainSettings(batch_size=4), 0)


CHUNK_BATCHES = 8  # mini-batches per kernel call: ``pulse`` runs between calls (milliseconds apart)


def flat_params(widths, degree: int, params: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The parameters as the kernel's flat float32 vector (each layer's ``layer_matrix``,
    rounded to float32) and the layers' offsets in it."""
    mats = [layer_matrix(params[f"layers.{j}.coeffs"]).astype(np.float32) for j in range(len(widths) - 1)]
    offsets = np.cumsum([0] + [m.size for m in mats[:-1]]).astype(np.int64)
    return np.concatenate([m.ravel() for m in mats]), offsets


def unflat_params(widths, degree: int, theta: np.ndarray) -> dict[str, np.ndarray]:
    """The inverse of ``flat_params``: ``{"layers.<j>.coeffs": (in, out, degree + 1) float64}``."""
    out, at = {}, 0
    for j, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        size = (degree + 1) * a * b
        w = theta[at:at + size].astype(np.float64).reshape(degree + 1, a, b)
        out[f"layers.{j}.coeffs"] = np.ascontiguousarray(w.transpose(1, 2, 0))
        at += size
    return out


def train_params(widths, degree: int, params: dict[str, np.ndarray], x: np.ndarray, y: np.ndarray,
                 settings: TrainSettings, seed: int, pulse: Callable[[], None] | None = None,
                 anchor: dict[str, np.ndarray] | None = None) -> tuple[dict[str, np.ndarray], float]:
    """Adam on the MSE between the network's output for ``x`` [n, in] and ``y`` [n] (both
    scaled), from ``params``, in the kernel (``agents.train_kernel``, float32): the new
    parameters (float64 holding float32 values) and the mean loss of the last epoch. The
    same inputs give the same bits on any x86-64 CPU. Each epoch visits the samples in
    ``numpy.random.Generator(PCG64(seed))``'s permutations, in mini-batches of
    ``batch_size``. ``pulse()``, if given, is called every ``CHUNK_BATCHES`` mini-batches.
    The proximal term ``(fedprox_mu / 2) ||theta - anchor||^2`` pulls towards ``anchor``
    (default: ``params`` themselves, FedProx; another model, e.g. Ditto's global one)."""
    if len(x) == 0:
        raise ValueError("no training samples")
    widths = np.asarray(widths, dtype=np.int64)
    theta, offsets = flat_params(widths, degree, params)
    anchor = theta.copy() if anchor is None else flat_params(widths, degree, anchor)[0]
    m, v, steps = np.zeros_like(theta), np.zeros_like(theta), np.zeros(1, np.int64)
    x32 = np.asarray(x, dtype=np.float32)
    y32 = np.asarray(y, dtype=np.float32).reshape(-1)
    rng = np.random.Generator(np.random.PCG64(seed))
    starts = np.arange(0, len(x32), settings.batch_size, dtype=np.int64)
    last = 0.0
    for _ in range(settings.epochs):
        order = rng.permutation(len(x32))
        xt, ys = np.ascontiguousarray(x32[order].T), np.ascontiguousarray(y32[order])  # feature-major
        sse = np.zeros(1)
        for c in range(0, len(starts), CHUNK_BATCHES):
            train_batches(theta, m, v, steps, widths, offsets, degree, xt, ys, starts[c:c + CHUNK_BATCHES],
                          settings.batch_size, settings.learning_rate, settings.fedprox_mu, anchor, sse)
            if pulse is not None:
                pulse()
        last = float(sse[0]) / len(x32)
    return unflat_params(widths, degree, theta), last


def train_local(model, x: np.ndarray, y: np.ndarray, settings: TrainSettings, seed: int,
                pulse: Callable[[], None] | None = None) -> float:
    """``train_params`` on a torch ``ChebyKAN``'s parameters, in place; returns the mean
    training loss of the last epoch."""
    new, loss = train_params(model.widths, model.degree, get_params(model), x, y, settings, seed, pulse)
    set_params(model, new)
    return loss


def local_update(spec: ModelSpec, settings: TrainSettings, x, y, params: dict, seed: int,
                 pulse=None) -> tuple[dict, float, float]:
    """One client's local training from the global ``params``: its new parameters, the mean
    loss of its last epoch and the wall time it took (s). Pure: the same inputs give the same
    update bit for bit wherever it runs (``train_params``: any CPU, alone or on a worker
    pool beside other clients), so a shell may run it ahead. ``pulse``: the process's
    heartbeat, called every few mini-batches."""
    t0 = time.perf_counter()
    new, loss = train_params(spec.widths, spec.degree, params, x, y, settings, seed, pulse)
    return new, loss, time.perf_counter() - t0


def round_seed(seed: int, gen_index: int, round_: int) -> int:
    """The seed of a client's local training in a round: from the scenario seed, the client's
    column among the case's generators (``gen_index``) and the round."""
    return (seed * 1_000_003 + gen_index * 10_007 + round_) % (2**31)


# --- personalization (Ditto) --------------------------------------------------------------------

PERSONAL_SEED_OFFSET = 2**30  # a personal model's training seed: the round seed + this, mod 2^31


def proximal_gradient(v: dict[str, np.ndarray], anchor: dict[str, np.ndarray], lam: float) -> dict[str, np.ndarray]:
    """The gradient of Ditto's proximal term ``(lam/2) ||v - anchor||^2`` with respect to v:
    ``lam (v - anchor)`` per parameter (a descent step moves v towards the anchor)."""
    return {k: lam * (np.asarray(v[k], dtype=np.float64) - anchor[k]) for k in v}


def personal_update(spec: ModelSpec, settings: TrainSettings, x, y, personal: dict, anchor: dict, lam: float,
                    seed: int, pulse=None) -> tuple[dict, float, float]:
    """Ditto's personal step: from the client's personal model ``personal``, ``train_params``
    with the proximal term ``(lam/2) ||v - anchor||^2`` towards the round's global model
    ``anchor`` (the kernel's FedProx term with another anchor). (parameters, MSE of the last
    epoch, wall s); pure like ``local_update``."""
    t0 = time.perf_counter()
    new, loss = train_params(spec.widths, spec.degree, personal, x, y, replace(settings, fedprox_mu=lam), seed, pulse,
                             anchor=anchor)
    return new, loss, time.perf_counter() - t0


def ditto_update(spec: ModelSpec, settings: TrainSettings, x, y, params: dict, personal: dict, lam: float, seed: int,
                 pulse=None) -> tuple[dict, float, float, dict]:
    """A Ditto client's round: ``local_update`` of the global ``params`` (what is aggregated)
    and ``personal_update`` of its personal model towards ``params``, seeded ``seed`` and
    ``seed + PERSONAL_SEED_OFFSET``. (global update, its loss, wall s of both, personal model)."""
    new_params, loss, wall = local_update(spec, settings, x, y, params, seed, pulse)
    mine, _, wall_p = personal_update(spec, settings, x, y, personal, params, lam,
                                      (seed + PERSONAL_SEED_OFFSET) % (2**31), pulse)
    return new_params, loss, wall + wall_p, mine
