"""The local-training kernel: forward, backward and Adam of a ChebyKAN, float32, in numba.

Pure and fixed in its arithmetic, so that a client's update is the same bits on every
x86-64 CPU, alone or beside other clients:

- every sum has one order, written out in the loops. A mini-batch is held feature-major
  (``[feature, sample]``) and the loops that vectorize run across samples, whose
  accumulators are independent: a layer's output sums its basis rows ``k`` ascending; a
  basis term's gradient sums the layer's outputs ascending; a weight's gradient sums the
  batch's samples in order (that loop vectorizes across the layer's outputs). The SIMD
  width (SSE, AVX2, AVX-512) only decides how many independent accumulators one
  instruction computes, not what is added to what;
- numba without ``fastmath``: LLVM may not reassociate float operations nor contract
  ``a * b + c`` into an FMA (``tests/unit/test_train_kernel.py`` checks the machine code
  for FMA instructions);
- no BLAS, no libm: ``tanh`` is the rational function ``plant.portable_math.tanh32``
  (``+ - * /`` only), one thread.

Parameters are one flat float32 vector ``theta``: layer ``l`` is the matrix ``W[k, o]``,
``k = n * in + i`` (degree-major, the layout of ``policy.layer_matrix``), at
``offsets[l]``. The network: ``h_{l+1}[o] = sum_k T_n(tanh h_l[i]) W_l[k, o]``, the output
``h_L[0]``, loss ``mean((h_L - y)^2)``, optionally FedProx ``(mu / 2) ||theta - anchor||^2``.
Adam (beta 0.9, 0.999, eps 1e-8) as torch's, its bias corrections ``1 - beta^t`` by
repeated products in float64.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fedgrid.plant.portable_math import tanh32

BETA1, BETA2, EPS = 0.9, 0.999, 1e-8
F0, F1 = np.float32(0.0), np.float32(1.0)


@njit(cache=True, error_model="numpy")
def forward(theta, widths, offsets, degree, h, u, basis, nb):
    """The batch's forward pass: ``h[0, :in, :nb]`` holds the inputs; fills ``u`` (tanh of
    each layer's input), ``basis`` (its Chebyshev terms) and ``h[l + 1]``."""
    for j in range(widths.size - 1):
        n_in, n_out, base = widths[j], widths[j + 1], offsets[j]
        for i in range(n_in):
            for b in range(nb):
                t = tanh32(h[j, i, b])
                u[j, i, b] = t
                basis[j, i, b] = F1
                basis[j, n_in + i, b] = t
        for n in range(2, degree + 1):
            for i in range(n_in):
                k, k1, k2 = n * n_in + i, (n - 1) * n_in + i, (n - 2) * n_in + i
                for b in range(nb):
                    basis[j, k, b] = (u[j, i, b] + u[j, i, b]) * basis[j, k1, b] - basis[j, k2, b]
        n_k = (degree + 1) * n_in
        for o in range(n_out):
            for b in range(nb):
                h[j + 1, o, b] = F0
            k = 0
            while k + 4 <= n_k:  # four basis rows per pass over the samples: the same sums, in order
                w0, w1 = theta[base + k * n_out + o], theta[base + (k + 1) * n_out + o]
                w2, w3 = theta[base + (k + 2) * n_out + o], theta[base + (k + 3) * n_out + o]
                for b in range(nb):
                    h[j + 1, o, b] = ((((h[j + 1, o, b] + w0 * basis[j, k, b]) + w1 * basis[j, k + 1, b])
                                      + w2 * basis[j, k + 2, b]) + w3 * basis[j, k + 3, b])
                k += 4
            while k < n_k:
                w0 = theta[base + k * n_out + o]
                for b in range(nb):
                    h[j + 1, o, b] += w0 * basis[j, k, b]
                k += 1


@njit(cache=True, error_model="numpy")
def weight_gradient(grad, base, basis, g, gt, bt, gwt, n_k, n_out, nb):
    """``grad[base + k * n_out + o] = sum_b basis[k, b] g[o, b]``, the samples ``b`` in
    order (``acc += basis g``, one sample after the other). Two loop nests, picked by the
    layer's shape for speed, add the same numbers in the same order: the longer of the
    rows (basis terms or outputs) is the vectorized inner loop."""
    if n_k >= n_out:  # over the basis terms: basis transposed, [sample, k]; rows of W^T
        for k in range(n_k):
            for b in range(nb):
                bt[b, k] = basis[k, b]
        for o in range(n_out):
            for k in range(n_k):
                gwt[o, k] = F0
            b = 0
            while b + 4 <= nb:  # four samples per pass over the row: the same sums, in order
                w0, w1, w2, w3 = g[o, b], g[o, b + 1], g[o, b + 2], g[o, b + 3]
                for k in range(n_k):
                    gwt[o, k] = (((gwt[o, k] + w0 * bt[b, k]) + w1 * bt[b + 1, k]) + w2 * bt[b + 2, k]) + w3 * bt[b + 3, k]
                b += 4
            while b < nb:
                w0 = g[o, b]
                for k in range(n_k):
                    gwt[o, k] += w0 * bt[b, k]
                b += 1
            for k in range(n_k):
                grad[base + k * n_out + o] = gwt[o, k]
    else:  # over the outputs: g transposed, [sample, output]; rows of W
        for o in range(n_out):
            for b in range(nb):
                gt[b, o] = g[o, b]
        for k in range(n_k):
            row = base + k * n_out
            for o in range(n_out):
                grad[row + o] = F0
            for b in range(nb):
                t = basis[k, b]
                for o in range(n_out):
                    grad[row + o] += t * gt[b, o]


@njit(cache=True, error_model="numpy")
def backward(theta, grad, widths, offsets, degree, u, basis, g, gt, bt, gwt, gbasis, work, nb):
    """The batch's backward pass from ``g[:1, :nb]`` (d loss / d output per sample):
    writes every weight's gradient to ``grad`` (``g`` is overwritten on the way; ``gt``,
    ``bt``, ``gwt``, ``gbasis`` and ``work`` [3, batch] are scratch)."""
    s, d_prev, d_cur = work[0], work[1], work[2]
    for j in range(widths.size - 2, -1, -1):
        n_in, n_out, base = widths[j], widths[j + 1], offsets[j]
        n_k = (degree + 1) * n_in
        weight_gradient(grad, base, basis[j], g, gt, bt, gwt, n_k, n_out, nb)
        if j == 0:
            break
        for k in range(n_k):  # d loss / d basis[k, b] = sum over the outputs in order of W[k, o] g[o, b]
            for b in range(nb):
                gbasis[k, b] = F0
            row = base + k * n_out
            o = 0
            while o + 4 <= n_out:  # four outputs per pass over the samples: the same sums, in order
                w0, w1, w2, w3 = theta[row + o], theta[row + o + 1], theta[row + o + 2], theta[row + o + 3]
                for b in range(nb):
                    gbasis[k, b] = (((gbasis[k, b] + w0 * g[o, b]) + w1 * g[o + 1, b]) + w2 * g[o + 2, b]) + w3 * g[o + 3, b]
                o += 4
            while o < n_out:
                w0 = theta[row + o]
                for b in range(nb):
                    gbasis[k, b] += w0 * g[o, b]
                o += 1
        for i in range(n_in):  # d/du of sum_n gbasis_n T_n(u), n = 1..degree (T_n' by its recurrence), then tanh'
            for b in range(nb):
                s[b] = gbasis[n_in + i, b]
                d_prev[b] = F0
                d_cur[b] = F1
            for n in range(2, degree + 1):
                k, k1 = n * n_in + i, (n - 1) * n_in + i
                for b in range(nb):
                    ui, t1 = u[j, i, b], basis[j, k1, b]
                    d_next = (t1 + t1) + (ui + ui) * d_cur[b] - d_prev[b]
                    d_prev[b] = d_cur[b]
                    d_cur[b] = d_next
                    s[b] += gbasis[k, b] * d_next
            for b in range(nb):
                ui = u[j, i, b]
                g[i, b] = s[b] * (F1 - ui * ui)


@njit(cache=True, error_model="numpy")
def train_batches(theta, m, v, steps, widths, offsets, degree, xt, ys, starts, batch_size, lr, mu, anchor, sse):
    """Adam steps on the mini-batches that begin at ``starts`` (columns of the shuffled
    inputs ``xt`` [in, N] and of ``ys`` [N], float32), in place on ``theta``, ``m``, ``v``
    (float32) and ``steps`` (int64 [1], Adam's step count). Adds the batches' squared
    errors to ``sse[0]`` (float64, sample after sample, so the sum does not depend on how
    the batches are split into calls)."""
    n_layers = widths.size - 1
    width = 0
    for w in widths:
        width = max(width, w)
    h = np.zeros((n_layers + 1, width, batch_size), np.float32)
    u = np.zeros((n_layers, width, batch_size), np.float32)
    basis = np.zeros((n_layers, (degree + 1) * width, batch_size), np.float32)
    g = np.zeros((width, batch_size), np.float32)
    gt = np.zeros((batch_size, width), np.float32)
    bt = np.zeros((batch_size, (degree + 1) * width), np.float32)
    gwt = np.zeros((width, (degree + 1) * width), np.float32)
    work = np.zeros((3, batch_size), np.float32)
    gbasis = np.zeros(((degree + 1) * width, batch_size), np.float32)
    grad = np.zeros(theta.size, np.float32)
    mu32, lr_d = np.float32(mu), np.float64(lr)
    b1, b2 = np.float32(BETA1), np.float32(BETA2)
    c1, c2 = np.float32(1.0 - BETA1), np.float32(1.0 - BETA2)
    eps = np.float32(EPS)
    n = ys.size
    for start in starts:
        nb = min(start + batch_size, n) - start
        for i in range(widths[0]):
            for b in range(nb):
                h[0, i, b] = xt[i, start + b]
        forward(theta, widths, offsets, degree, h, u, basis, nb)
        gscale = np.float32(2.0 / nb)
        for b in range(nb):
            diff = h[n_layers, 0, b] - ys[start + b]
            sse[0] += np.float64(diff) * np.float64(diff)
            g[0, b] = diff * gscale
        backward(theta, grad, widths, offsets, degree, u, basis, g, gt, bt, gwt, gbasis, work, nb)
        if mu > 0:
            for p in range(grad.size):
                grad[p] += mu32 * (theta[p] - anchor[p])
        steps[0] += 1
        bc1, bc2 = 1.0, 1.0
        for _ in range(steps[0]):
            bc1 *= BETA1
            bc2 *= BETA2
        step_size = np.float32(lr_d / (1.0 - bc1))
        bc2_sqrt = np.float32(np.sqrt(1.0 - bc2))
        for p in range(theta.size):
            gp = grad[p]
            m[p] = b1 * m[p] + c1 * gp
            v[p] = b2 * v[p] + c2 * (gp * gp)
            theta[p] -= step_size * (m[p] / (np.sqrt(v[p]) / bc2_sqrt + eps))
