"""The kernels' machine code: no fused multiply-add and no fast-math flag in the training
kernel (what makes its sums the documented float32 arithmetic on every x86-64 CPU) nor in the
plant's portable arithmetic (``plant.portable_math``, ``plant.portable_linalg``, the swing
equation, the power flow's Jacobian, the Kron reduction, the controller's inference). A
system test by cost: each kernel is compiled afresh (a cached dispatcher cannot show its
code), some 12 s of LLVM on this machine for the training kernel."""

import re

import numpy as np
import pytest
from numba import njit, types

from fedgrid.agents import initial_draws, policy, train_kernel
from fedgrid.agents.policy import ModelSpec, initial_params
from fedgrid.agents.training import flat_params
from fedgrid.plant import control, dynamics, portable_linalg, portable_math, powerflow, reduction
from tests.unit.test_train_kernel import f32, kernel_pass

KERNELS = [(train_kernel.forward, "forward"), (train_kernel.backward, "backward"),
           (train_kernel.weight_gradient, "weight_gradient"), (train_kernel.train_batches, "train_batches"),
           (portable_math.log, "log"), (initial_draws._polar, "_polar")]


F, V, M, IV = types.float64, types.float64[::1], types.float64[:, ::1], types.int64[::1]
PLANT_KERNELS = [
    (portable_math.sincos, (F,)), (portable_math.exp, (F,)), (portable_math.tanh, (F,)),
    (portable_math.atan, (F,)), (portable_math.atan2, (F, F)), (portable_math.cabs, (F, F)),
    (portable_math.sincos_array, (V,)), (dynamics.electrical_power, (V, M, M)),
    (dynamics.rk4_step, (V, V, V, M, M, V, V, V, F)),
    (control.deployment_setpoints, (IV, V, V, V, M, M, V, F, F)),
    (portable_linalg.lu_solve_real, (M, M)), (portable_linalg.lu_solve_complex, (M, M, M, M)),
    (portable_linalg.matvec, (M, V)), (portable_linalg.cmatvec, (M, M, V, V)),
    (powerflow._jacobian, (M, M, V, V, V, V, V, V)), (reduction._kron, (M, M, IV, V)),
    (policy._layer, (M, M)),
]


@pytest.mark.parametrize("kernel,sig", PLANT_KERNELS, ids=[k.py_func.__name__ for k, _ in PLANT_KERNELS])
def test_the_plant_kernels_have_no_fma_and_no_fast_math(kernel, sig):
    """The plant's step, set-up, metrics and the controller's inference: the same check."""
    fresh = njit(error_model="numpy")(kernel.py_func)
    fresh.compile(sig)
    asm = "\n".join(fresh.inspect_asm().values())
    ir = "\n".join(fresh.inspect_llvm().values())
    name = kernel.py_func.__name__
    assert asm and not re.search(r"\bvf(n)?m(add|sub)", asm), f"{name}: FMA in the machine code"
    assert not re.search(r"= f(add|sub|mul|div) (fast|reassoc|contract|afn|arcp)", ir), f"{name}: fast-math flags"


@pytest.mark.parametrize("kernel,name", KERNELS, ids=[n for _, n in KERNELS])
def test_the_machine_code_has_no_fma_and_the_ir_no_fast_math(kernel, name):
    """numba without fastmath: no fused multiply-add on a CPU that has one (this one: AVX-512,
    FMA), and no reassociation/contraction flag on any float operation in LLVM's IR."""
    fresh = njit(error_model="numpy")(kernel.py_func)  # a cached dispatcher cannot show its code
    for sig in ["float64(float64)"] if name == "log" else kernel.signatures or _signature(name):
        fresh.compile(sig)
    asm = "\n".join(fresh.inspect_asm().values())
    ir = "\n".join(fresh.inspect_llvm().values())
    assert asm and not re.search(r"\bvf(n)?m(add|sub)", asm), f"{name}: FMA in the machine code"
    assert not re.search(r"= f(add|sub|mul|div) (fast|reassoc|contract|afn|arcp)", ir), f"{name}: fast-math flags"
    assert "fsub" in ir or "fadd" in ir or "fmul" in ir


def _signature(name):
    """The kernels' signatures when this process has not called them yet: call each once."""
    spec = ModelSpec((4, 6, 1), 2, True)
    params = initial_params(spec, 0)
    theta, offsets = flat_params(spec.widths, spec.degree, params)
    kernel_pass(spec.widths, spec.degree, theta, offsets, np.zeros((3, 4), f32))
    m, v, steps = np.zeros_like(theta), np.zeros_like(theta), np.zeros(1, np.int64)
    train_kernel.train_batches(theta, m, v, steps, np.array(spec.widths, dtype=np.int64), offsets, spec.degree,
                               np.zeros((4, 3), f32), np.zeros(3, f32), np.array([0], dtype=np.int64), 3, 1e-3, 0.0, theta,
                               np.zeros(1))
    initial_draws.normal_draws(np.random.default_rng(0), 4)
    kernel = dict((n, k) for k, n in KERNELS)[name]
    return kernel.signatures
