"""Normal draws that are the same bits on every x86-64 (and any IEEE 754) CPU: the model's
initial coefficients.

torch's ``normal_`` is not (its AVX2 build fills float tensors of 16 or more with a
vectorized Box-Muller of its own: measured here, ``ATEN_CPU_CAPABILITY=default`` draws other
initial coefficients than ``avx2``/``avx512``), and libm's ``log`` is not guaranteed to be
(glibc picks an FMA variant of some functions at load time). Here: PCG64's integers
(numpy) to uniforms in [0, 1) (exact), Marsaglia's polar method with the portable ``log`` of
``plant.portable_math`` (``+ - * /`` and ``frexp``) and ``sqrt`` (correctly rounded), in a
fixed order, compiled by numba without ``fastmath`` (LLVM neither reassociates nor
contracts ``a * b + c`` into an FMA).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fedgrid.plant.portable_math import log


@njit(cache=True, error_model="numpy")
def _polar(uniforms, n):
    """Marsaglia's polar method: ``n`` standard normals from uniforms in [0, 1) taken in
    pairs; returns the normals and how many uniforms it used (-1 if it ran out)."""
    out = np.empty(n)
    j, used = 0, 0
    while j < n:
        if used + 2 > uniforms.size:
            return out, -1
        u, v = 2.0 * uniforms[used] - 1.0, 2.0 * uniforms[used + 1] - 1.0
        used += 2
        s = u * u + v * v
        if s >= 1.0 or s == 0.0:
            continue
        f = math.sqrt(-2.0 * log(s) / s)
        out[j] = u * f
        j += 1
        if j < n:
            out[j] = v * f
            j += 1
    return out, used


def normal_draws(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` standard normals (float64) from ``rng``: the same numbers on every CPU for a
    given numpy (PCG64's integers to uniforms is exact; the polar method uses ``log`` above)."""
    uniforms = rng.random(2 * n + 64)
    while True:
        out, used = _polar(uniforms, n)
        if used >= 0:
            return out
        uniforms = np.concatenate([uniforms, rng.random(n + 64)])
