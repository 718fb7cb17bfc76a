"""The training kernel (``agents.train_kernel``) and the initial draws (``agents.initial_draws``):
their arithmetic is what their docstrings say, bit for bit. One forward/backward of a few
samples, no training. That the machine code has no FMA and no fast-math flag is checked in
``tests/system/test_kernel_machine_code.py`` (it compiles every kernel afresh)."""

import numpy as np
import pytest
import torch

from fedgrid.agents import initial_draws
from fedgrid.agents.chebykan import ChebyKAN
from fedgrid.agents.policy import ModelSpec, initial_params
from fedgrid.agents.train_kernel import backward, forward, tanh32
from fedgrid.agents.training import flat_params, set_params, unflat_params
from fedgrid.plant import portable_math as pm

f32 = np.float32


def ref_tanh(x):
    """``tanh32`` in numpy float32 scalars, step by step as documented."""
    x = min(max(f32(x), -pm.TANH_CLAMP), pm.TANH_CLAMP)
    x2 = x * x
    p = x2 * pm.A13 + pm.A11
    for a in (pm.A9, pm.A7, pm.A5, pm.A3, pm.A1):
        p = x2 * p + a
    q = x2 * pm.B6 + pm.B4
    q = x2 * q + pm.B2
    q = x2 * q + pm.B0
    return (x * p) / q


def ref_pass(mats, degree, xb):
    """Forward and backward of the mean squared error against target 0, in float32 scalars,
    every sum in the documented order: outputs over basis rows ascending, basis gradients
    over outputs ascending, weight gradients over the samples in order."""
    nb = len(xb)
    acts, us, bases = [list(map(list, xb))], [], []
    for w in mats:
        n_in, n_out = w.shape[0] // (degree + 1), w.shape[1]
        h, u_l, b_l = [], [], []
        for row in acts[-1]:
            u = [ref_tanh(v) for v in row]
            t = [f32(1.0)] * n_in + u
            for n in range(2, degree + 1):
                t += [(u[i] + u[i]) * t[(n - 1) * n_in + i] - t[(n - 2) * n_in + i] for i in range(n_in)]
            out = []
            for o in range(n_out):
                s = f32(0.0)
                for k in range(len(t)):
                    s = s + t[k] * w[k, o]
                out.append(s)
            h.append(out)
            u_l.append(u)
            b_l.append(t)
        acts.append(h)
        us.append(u_l)
        bases.append(b_l)
    scale = f32(2.0 / nb)
    g = [[acts[-1][b][0] * scale] for b in range(nb)]  # target 0
    grads = [None] * len(mats)
    for j in range(len(mats) - 1, -1, -1):
        w = mats[j]
        n_in, n_out = w.shape[0] // (degree + 1), w.shape[1]
        gw = np.zeros_like(w)
        for k in range(w.shape[0]):
            for o in range(n_out):
                s = f32(0.0)
                for b in range(nb):
                    s = s + bases[j][b][k] * g[b][o]
                gw[k, o] = s
        grads[j] = gw
        if j == 0:
            break
        g_new = []
        for b in range(nb):
            gb = []
            for k in range(w.shape[0]):
                s = f32(0.0)
                for o in range(n_out):
                    s = s + w[k, o] * g[b][o]
                gb.append(s)
            row = []
            for i in range(n_in):
                ui = us[j][b][i]
                d_prev, d_cur, s = f32(0.0), f32(1.0), gb[n_in + i]
                for n in range(2, degree + 1):
                    t1 = bases[j][b][(n - 1) * n_in + i]
                    d_next = (t1 + t1) + (ui + ui) * d_cur - d_prev
                    d_prev, d_cur = d_cur, d_next
                    s = s + gb[n * n_in + i] * d_next
                row.append(s * (f32(1.0) - ui * ui))
            g_new.append(row)
        g = g_new
    return acts[-1], grads


def kernel_pass(widths, degree, theta, offsets, xb):
    widths = np.asarray(widths, dtype=np.int64)
    nb, width = len(xb), int(widths.max())
    n_layers, n_k = len(widths) - 1, (degree + 1) * width
    h = np.zeros((n_layers + 1, width, nb), f32)
    u = np.zeros((n_layers, width, nb), f32)
    basis = np.zeros((n_layers, n_k, nb), f32)
    h[0, :widths[0]] = xb.T
    forward(theta, widths, offsets, degree, h, u, basis, nb)
    g = np.zeros((width, nb), f32)
    g[0] = h[n_layers, 0] * f32(2.0 / nb)
    grad = np.zeros_like(theta)
    backward(theta, grad, widths, offsets, degree, u, basis, g, np.zeros((nb, width), f32), np.zeros((nb, n_k), f32),
             np.zeros((width, n_k), f32), np.zeros((n_k, nb), f32), np.zeros((3, nb), f32), nb)
    return h[n_layers, 0], grad


@pytest.mark.parametrize("widths,degree", [((3, 5, 2, 1), 3), ((1, 8, 1), 2), ((4, 6, 1), 4)])
def test_forward_and_backward_are_the_documented_sums_bit_for_bit(widths, degree):
    """Both loop nests of the weight gradient (fewer basis terms than outputs: (1, 8, 1)),
    against float32 scalar arithmetic in the documented order."""
    spec = ModelSpec(widths, degree, len(widths) == 4)
    params = initial_params(spec, 3)
    theta, offsets = flat_params(widths, degree, params)
    xb = np.random.default_rng(1).normal(0, 2, (7, widths[0])).astype(f32)
    out, grad = kernel_pass(widths, degree, theta, offsets, xb)
    mats = [theta[a:a + (degree + 1) * i * o].reshape((degree + 1) * i, o)
            for a, i, o in zip(offsets, widths[:-1], widths[1:])]
    ref_out, ref_grads = ref_pass(mats, degree, xb)
    assert np.array_equal(out, np.array([r[0] for r in ref_out], dtype=f32))
    assert np.array_equal(grad, np.concatenate([g.ravel() for g in ref_grads]))


def test_the_gradients_are_torchs_autograd_within_float32_rounding():
    widths, degree = (4, 16, 8, 1), 4
    params = initial_params(ModelSpec(widths, degree, True), 5)
    theta, offsets = flat_params(widths, degree, params)
    xb = np.random.default_rng(2).normal(0, 1, (50, 4)).astype(f32)
    out, grad = kernel_pass(widths, degree, theta, offsets, xb)
    net = ChebyKAN(list(widths), degree).double()
    set_params(net, params)
    y = net(torch.as_tensor(xb, dtype=torch.float64))
    torch.mean(y ** 2).backward()
    assert np.allclose(out, y.detach().numpy()[:, 0], rtol=1e-5, atol=1e-6)
    ref = {f"layers.{j}.coeffs": layer.weight.grad.view(degree + 1, a, b).permute(1, 2, 0)
           for j, (layer, a, b) in enumerate(zip(net.layers, widths[:-1], widths[1:]))}
    mine = unflat_params(widths, degree, grad)
    for k, v in ref.items():
        assert np.allclose(mine[k], v.numpy(), rtol=1e-4, atol=1e-6 * np.abs(v.numpy()).max()), k


def test_tanh32_is_tanh_to_a_few_float32_ulp_and_odd():
    x = np.concatenate([np.linspace(-12, 12, 20001), np.geomspace(1e-8, 9, 2000)]).astype(f32)
    t = np.array([tanh32(v) for v in x], dtype=f32)  # float32 values (numba hands them back as Python floats)
    assert np.max(np.abs(t.astype(np.float64) - np.tanh(x.astype(np.float64)))) < 4 * np.finfo(f32).eps
    assert np.array_equal(np.array([tanh32(-v) for v in x], dtype=f32), -t) and np.all(np.abs(t) <= 1)
    assert all(ref_tanh(v) == tanh32(v) for v in x[::97])


def test_the_initial_draws_are_normal_and_fixed():
    """(The portable ``log`` they use is checked against an exact reference in
    ``test_portable_math.py``.)"""
    z = initial_draws.normal_draws(np.random.default_rng(0), 200_000)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1) < 0.01 and abs(np.mean(z ** 4) - 3) < 0.05
    a, b = initial_params(ModelSpec(), 7), initial_params(ModelSpec(), 7)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    c = a["layers.1.coeffs"]  # (32, 16, 5): std 1 / (32 * 5), float32 values
    assert c.shape == (32, 16, 5) and abs(c.std() * 160 - 1) < 0.05 and np.array_equal(c, c.astype(f32))
    assert not np.array_equal(a["layers.0.coeffs"], initial_params(ModelSpec(), 8)["layers.0.coeffs"])
