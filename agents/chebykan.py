"""ChebyKAN: Kolmogorov-Arnold layers with Chebyshev-polynomial edges (torch).

Layer ``i -> o`` of degree d: ``y_o = sum_i sum_{n=0..d} c[i, o, n] T_n(tanh x_i)``, with
``T_0 = 1, T_1 = x, T_n = 2 x T_{n-1} - T_{n-2}`` (the recurrence, not ``cos(n acos x)``).
Coefficients have shape ``(in, out, degree + 1)``. Training uses this torch module; the
agents' per-step inference is the numpy/numba twin in ``agents.policy``.
"""

from __future__ import annotations

import torch
from torch import nn


class ChebyKANLayer(nn.Module):
    def __init__(self, in_features: int, out_features: int, degree: int):
        super().__init__()
        if degree < 1:
            raise ValueError("degree must be >= 1")
        self.in_features, self.out_features, self.degree = in_features, out_features, degree
        self.coeffs = nn.Parameter(torch.empty(in_features, out_features, degree + 1))
        nn.init.normal_(self.coeffs, mean=0.0, std=1.0 / (in_features * (degree + 1)))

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
        return self.basis(x) @ self.coeffs.permute(2, 0, 1).reshape(-1, self.out_features)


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
