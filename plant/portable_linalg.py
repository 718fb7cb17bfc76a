"""Dense linear algebra in a fixed order: the same bits on every x86-64 CPU.

BLAS and LAPACK are not (OpenBLAS picks its kernels by CPU: ``OPENBLAS_CORETYPE`` moves
the bits of a product or a solve), nor numpy's complex products (an FMA on AVX2 machines).
Here: LU with partial pivoting (the first row of largest modulus, ``|re| + |im|`` for a
complex matrix) and forward/back substitution, every sum in ascending index order, complex
numbers as (re, im) float64 pairs, numba without ``fastmath`` (no FMA contraction, no
reassociation). For the power flow's Jacobian (real, n < 400) and the Kron reduction's bus
admittance (complex, n < 200): dense O(n^3), a few ms. Accuracy: backward stable as
LAPACK's ``getrf``/``getrs`` (the same algorithm), checked against numpy in
``tests/unit/test_portable_linalg.py`` to 1e-13 relative on the shipped cases.
"""

from __future__ import annotations

import numpy as np
from numba import njit


class SingularMatrix(np.linalg.LinAlgError):
    """A zero pivot: the matrix is singular (to working precision)."""


@njit(cache=True, error_model="numpy")
def lu_solve_real(a, b):
    """Solve ``a x = b`` in place of copies; ``b`` [n, m]. Returns (x, ok)."""
    n = a.shape[0]
    m = b.shape[1]
    a = a.copy()
    x = b.copy()
    for c in range(n):
        p = c
        best = abs(a[c, c])
        for r in range(c + 1, n):
            if abs(a[r, c]) > best:
                best = abs(a[r, c])
                p = r
        if best == 0.0 or best != best:
            return x, False
        if p != c:
            for k in range(n):
                a[c, k], a[p, k] = a[p, k], a[c, k]
            for k in range(m):
                x[c, k], x[p, k] = x[p, k], x[c, k]
        piv = a[c, c]
        for r in range(c + 1, n):
            f = a[r, c] / piv
            if f != 0.0:
                for k in range(c + 1, n):
                    a[r, k] = a[r, k] - f * a[c, k]
                for k in range(m):
                    x[r, k] = x[r, k] - f * x[c, k]
    for c in range(n - 1, -1, -1):
        for k in range(m):
            s = x[c, k]
            for j in range(c + 1, n):
                s = s - a[c, j] * x[j, k]
            x[c, k] = s / a[c, c]
    return x, True


@njit(cache=True, error_model="numpy")
def lu_solve_complex(ar, ai, br, bi):
    """Solve ``(ar + j ai) x = br + j bi`` (``b`` [n, m]). Returns (xr, xi, ok)."""
    n = ar.shape[0]
    m = br.shape[1]
    ar, ai = ar.copy(), ai.copy()
    xr, xi = br.copy(), bi.copy()
    for c in range(n):
        p = c
        best = abs(ar[c, c]) + abs(ai[c, c])
        for r in range(c + 1, n):
            mag = abs(ar[r, c]) + abs(ai[r, c])
            if mag > best:
                best = mag
                p = r
        if best == 0.0 or best != best:
            return xr, xi, False
        if p != c:
            for k in range(n):
                ar[c, k], ar[p, k] = ar[p, k], ar[c, k]
                ai[c, k], ai[p, k] = ai[p, k], ai[c, k]
            for k in range(m):
                xr[c, k], xr[p, k] = xr[p, k], xr[c, k]
                xi[c, k], xi[p, k] = xi[p, k], xi[c, k]
        den = ar[c, c] * ar[c, c] + ai[c, c] * ai[c, c]
        inv_r = ar[c, c] / den  # 1 / pivot
        inv_i = -ai[c, c] / den
        for r in range(c + 1, n):
            fr = ar[r, c] * inv_r - ai[r, c] * inv_i
            fi = ar[r, c] * inv_i + ai[r, c] * inv_r
            if fr != 0.0 or fi != 0.0:
                for k in range(c + 1, n):
                    ar[r, k] = ar[r, k] - (fr * ar[c, k] - fi * ai[c, k])
                    ai[r, k] = ai[r, k] - (fr * ai[c, k] + fi * ar[c, k])
                for k in range(m):
                    xr[r, k] = xr[r, k] - (fr * xr[c, k] - fi * xi[c, k])
                    xi[r, k] = xi[r, k] - (fr * xi[c, k] + fi * xr[c, k])
    for c in range(n - 1, -1, -1):
        den = ar[c, c] * ar[c, c] + ai[c, c] * ai[c, c]
        for k in range(m):
            sr = xr[c, k]
            si = xi[c, k]
            for j in range(c + 1, n):
                sr = sr - (ar[c, j] * xr[j, k] - ai[c, j] * xi[j, k])
                si = si - (ar[c, j] * xi[j, k] + ai[c, j] * xr[j, k])
            xr[c, k] = (sr * ar[c, c] + si * ai[c, c]) / den
            xi[c, k] = (si * ar[c, c] - sr * ai[c, c]) / den
    return xr, xi, True


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` for a real or complex square ``a`` and ``b`` [n] or [n, m] (the dtype of
    ``a``); ``SingularMatrix`` (a ``numpy.linalg.LinAlgError``) at a zero pivot."""
    a = np.asarray(a)
    b = np.asarray(b)
    vec = b.ndim == 1
    b2 = b.reshape(b.shape[0], -1)
    if np.iscomplexobj(a) or np.iscomplexobj(b):
        a = a.astype(complex)
        b2 = b2.astype(complex)
        xr, xi, ok = lu_solve_complex(np.ascontiguousarray(a.real), np.ascontiguousarray(a.imag),
                                       np.ascontiguousarray(b2.real), np.ascontiguousarray(b2.imag))
        x = complex_array(xr, xi)
    else:
        x, ok = lu_solve_real(np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b2, dtype=float))
    if not ok:
        raise SingularMatrix("singular matrix")
    return x[:, 0] if vec else x


def inv(a: np.ndarray) -> np.ndarray:
    """``a^-1`` (real or complex square), as ``solve(a, I)``."""
    return solve(a, np.eye(a.shape[0], dtype=a.dtype))


@njit(cache=True, error_model="numpy")
def matvec(a, x):
    """``a x`` (real [n, m] times [m]), each row's sum over ``k`` ascending."""
    out = np.empty(a.shape[0])
    for i in range(a.shape[0]):
        s = 0.0
        for k in range(a.shape[1]):
            s += a[i, k] * x[k]
        out[i] = s
    return out


@njit(cache=True, error_model="numpy")
def cmatvec(gr, gi, xr, xi):
    """``(gr + j gi)(xr + j xi)`` as (re, im) [n], each row's sum over ``k`` ascending."""
    n = gr.shape[0]
    out_r = np.empty(n)
    out_i = np.empty(n)
    for i in range(n):
        sr = 0.0
        si = 0.0
        for k in range(gr.shape[1]):
            sr += gr[i, k] * xr[k] - gi[i, k] * xi[k]
            si += gr[i, k] * xi[k] + gi[i, k] * xr[k]
        out_r[i] = sr
        out_i[i] = si
    return out_r, out_i


def complex_array(re: np.ndarray, im: np.ndarray) -> np.ndarray:
    """The complex array ``re + j im``, assembled without arithmetic (bit-exact parts)."""
    out = np.empty(np.shape(re), dtype=complex)
    out.real = re
    out.imag = im
    return out
