"""ChebyKAN: Kolmogorov-Arnold layers with Chebyshev-polynomial edges (torch).

Layer ``i -> o`` of degree d: ``y_o = sum_i sum_{n=0..d} c[i, o, n] T_n(tanh x_i)``, with
``T_0 = 1, T_1 = x, T_n = 2 x T_{n-1} - T_{n-2}`` (the recurrence, not ``cos(n acos x)``).
Coefficients have shape ``(in, out, degree + 1)``. This torch module is the reference the
tests check the numba training kernel (``agents.train_kernel``) and the agents' per-step
inference (``agents.policy``) against, and a way to inspect a model; training does not use
it, nor torch.
"""

from __future__ import annotations

import torch
from torch import nn


class ChebyKANLayer(nn.Module):
    """The coefficients are held degree-major, ``weight[n * in + i, o] = c[i, o, n]``, the
    layout of the forward's one matmul, so that no step copies them (the kernel holds them in
    the same layout); ``coeffs`` and the state dict show them as ``(in, out, degree + 1)``."""

    def __init__(self, in_features: int, out_features: int, degree: int):
        super().__init__()
        if degree < 1:
            raise ValueError("degree must be >= 1")
        self.in_features, self.out_features, self.degree = in_features, out_features, degree
        c = torch.empty(in_features, out_features, degree + 1)
        nn.init.normal_(c, mean=0.0, std=1.0 / (in_features * (degree + 1)))
        self.weight = nn.Parameter(c.permute(2, 0, 1).reshape(-1, out_features).contiguous())
        self.register_state_dict_post_hook(_coeffs_out)
        self.register_load_state_dict_pre_hook(_coeffs_in)

    @property
    def coeffs(self) -> torch.Tensor:
        """``c[i, o, n]``, shape ``(in, out, degree + 1)`` (a view of ``weight``)."""
        return self.weight.view(self.degree + 1, self.in_features, self.out_features).permute(1, 2, 0)

    def basis(self, x: torch.Tensor) -> torch.Tensor:
        """``T_0..T_d`` of ``tanh(x)``: [batch, in] -> [batch, (degree + 1) * in], degree-major."""
        x = torch.tanh(x)
        terms = [torch.ones_like(x), x]
        for _ in range(2, self.degree + 1):
            terms.append(2.0 * x * terms[-1] - terms[-2])
        return torch.cat(terms, dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # one matmul with the coefficients laid out degree-major: 3x faster to train than an
        # einsum over a stacked basis (measured, batch 256, one thread)
        return self.basis(x) @ self.weight


def _coeffs_out(layer: ChebyKANLayer, state: dict, prefix: str, local_metadata) -> None:
    """State dict: ``<prefix>coeffs`` ``(in, out, degree + 1)`` in place of ``weight``."""
    w = state.pop(prefix + "weight")
    state[prefix + "coeffs"] = w.view(layer.degree + 1, layer.in_features, layer.out_features).permute(1, 2, 0)


def _coeffs_in(layer: ChebyKANLayer, state: dict, prefix: str, *rest) -> None:
    """Loading: ``<prefix>coeffs`` of the right shape becomes ``weight`` (a wrong one stays
    and is reported by ``load_state_dict``)."""
    c = state.get(prefix + "coeffs")
    if c is not None and tuple(c.shape) == (layer.in_features, layer.out_features, layer.degree + 1):
        del state[prefix + "coeffs"]
        state[prefix + "weight"] = c.permute(2, 0, 1).reshape(-1, layer.out_features)


class ChebyKAN(nn.Module):
    """A stack of ChebyKAN layers, e.g. ``[4, 32, 16, 1]`` of degree 4."""

    def __init__(self, widths: list[int], degree: int = 4):
        super().__init__()
        if len(widths) < 2:
            raise ValueError("widths needs an input and an output width")
        self.widths, self.degree = list(widths), degree
        self.layers = nn.ModuleList(ChebyKANLayer(a, b, degree) for a, b in zip(widths[:-1], widths[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = layer(x)
        return x
