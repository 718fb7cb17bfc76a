"""What produced a run: ``provenance.json`` in every run directory.

The fedgrid version and git commit (with ``dirty`` when the working tree differs from it),
the versions of the packages that shape the numbers, Python, the OS, the CPU (model, the
flags that decide float rounding and vector widths: a hash of the whole flag list and the
SIMD flags spelled out), the logical CPU count, torch's intra-op threads and the training
kernel's settings (``training_kernel``). Two runs with the same provenance (and scenario)
give the same model and trajectory, bit for bit; the model also on another x86-64 CPU with
the same versions; see docs/results.md, "Reproducibility".
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import subprocess
import sys
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import llvmlite.binding as llvm
import numpy as np
from numba import config

from fedgrid.agents.policy import MODEL_FORMAT
from fedgrid.testbed.runs.code_fingerprint import MODEL_ROOTS, RUN_ROOTS, code_modules, fingerprint

PACKAGES = ("fedgrid", "numpy", "scipy", "torch", "eclipse-zenoh", "msgpack", "networkx", "numba", "PyYAML")
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "amx_tile", "neon", "asimd")
SOURCE_ROOT = Path(__file__).resolve().parents[2]  # the checkout an editable install runs from
ENV_KEYS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "PYTHONHASHSEED", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_OPT",
            "OPENBLAS_CORETYPE", "GLIBC_TUNABLES", "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES")
PLANT_ARITHMETIC = "portable-v1"  # plant.portable_math + plant.portable_linalg; a change of their bits bumps it


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    """Git in the checkout this module runs from (an editable install); None for an installed copy."""
    try:
        if 'name = "fedgrid"' not in (SOURCE_ROOT / "pyproject.toml").read_text():
            return None
    except OSError:
        return None
    try:
        r = subprocess.run(["git", "-C", str(SOURCE_ROOT), *args], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def _cpu() -> dict:
    model, flags = platform.processor() or None, ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            name, _, value = line.partition(":")
            name = name.strip()
            if name in ("model name", "Model") and model in (None, ""):
                model = value.strip()
            elif name in ("flags", "Features") and not flags:
                flags = value.strip()
    except OSError:
        pass
    flag_set = set(flags.split())
    return {"model": model, "machine": platform.machine(), "logical_cpus": os.cpu_count(),
            "simd": [f for f in SIMD_FLAGS if f in flag_set],
            "flags_sha256": hashlib.sha256(" ".join(sorted(flag_set)).encode()).hexdigest()[:16] if flag_set else None}


@lru_cache(maxsize=1)
def _static() -> dict:
    commit = _git("rev-parse", "HEAD")
    return {
        "fedgrid": {"version": _version("fedgrid"), "commit": commit,
                    "dirty": None if commit is None else bool(_git("status", "--porcelain", "--untracked-files=no"))},
        "packages": {p: _version(p) for p in PACKAGES if p != "fedgrid"},
        "python": {"version": platform.python_version(), "implementation": platform.python_implementation(),
                   "executable": sys.executable},
        "os": {"system": platform.system(), "release": platform.release(), "libc": " ".join(platform.libc_ver()).strip()},
        "cpu": _cpu(),
    }


def plant_arithmetic() -> dict:
    """What the simulation's bits depend on and what they do not (``PLANT_ARITHMETIC``): the
    plant's step, set-up (power flow, Kron reduction), the control laws, the collection,
    the controller's inference, the metrics and the topology weights compute with the
    portable ``sin``/``cos``/``atan2``/``exp``/``tanh``/``log`` of ``plant.portable_math``
    and the fixed-order LU and products of ``plant.portable_linalg`` (numba, no fastmath, no
    FMA contraction): no BLAS/LAPACK, no libm, no numpy SIMD-dispatched complex or
    transcendental arithmetic. ``independent_of``: what differs by CPU and no longer moves
    a result (``openblas_core`` and ``numpy_simd`` are recorded beside, as information);
    ``depends_on``: what still does."""
    return {"name": PLANT_ARITHMETIC, "modules": ["fedgrid.plant.portable_math", "fedgrid.plant.portable_linalg"],
            "blas": None, "libm": False, "fastmath": False, "fma_contraction": False,
            "independent_of": ["openblas_core (OPENBLAS_CORETYPE)", "glibc libm variant (GLIBC_TUNABLES hwcaps)",
                               "numpy SIMD dispatch (NPY_DISABLE_CPU_FEATURES)"],
            "depends_on": ["the versions of numpy (PCG64 streams, its reductions' order) and numba/llvmlite (codegen)",
                           "slow-coherency areas (strategy coherent): LAPACK eigh, discrete areas only",
                           "strategy exponents other than 0 and 1 (coupling, closeness): libm pow/log/exp",
                           "adversaries' noise (numpy's normal: libm exp/log in its tail)"]}


def numpy_simd() -> list[str]:
    """numpy's SIMD targets enabled in this process beyond its baseline (``X86_V3`` ...):
    information only, the plant's arithmetic does not use them."""
    umath = getattr(getattr(np, "_core", None) or np.core, "_multiarray_umath", None)
    features = getattr(umath, "__cpu_features__", {})
    return [f for f in getattr(umath, "__cpu_dispatch__", []) if features.get(f)]


def openblas_core() -> str | None:
    """The kernel set numpy's OpenBLAS picked for this CPU (``SkylakeX``, ``Haswell``, ...):
    information (the plant's arithmetic does not use BLAS). None if it cannot be asked."""
    try:
        libs = sorted((Path(np.__file__).parent.parent / "numpy.libs").glob("*openblas*"))
        lib = ctypes.CDLL(str(libs[0]))
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_",
                     "openblas_get_corename"):
            f = getattr(lib, name, None)
            if f is not None:
                f.restype = ctypes.c_char_p
                return f().decode()
    except (OSError, IndexError, UnicodeDecodeError):
        pass
    return None


def _subnormals() -> bool:
    """Whether float32 arithmetic in this thread keeps subnormal numbers (False when a
    library set flush-to-zero or denormals-are-zero in MXCSR: then the training's tiny
    numbers round otherwise than on a machine that keeps them)."""
    tiny = np.float32(1e-38)
    return bool(tiny / np.float32(16.0) != 0) and bool(np.float32(1e-40) * np.float32(1.0) != 0)


def training_kernel() -> dict:
    """The settings that decide the training's bits (``agents.train_kernel``): the model
    format, float32, numba without fastmath (no reassociation, no FMA contraction), no BLAS,
    no libm (a rational ``tanh``; the initial draws' own ``log``), one thread; the LLVM
    target numba compiles for (its vector width changes no result, recorded to show it),
    and whether subnormals are kept."""
    return {"name": "fedgrid.agents.train_kernel", "model_format": MODEL_FORMAT, "dtype": "float32",
            "fastmath": False, "fma_contraction": False, "blas": None, "libm": False, "threads": 1,
            "llvm_cpu": config.CPU_NAME or llvm.get_host_cpu_name(), "subnormals": _subnormals()}


def provenance() -> dict:
    """This process's provenance. ``code``: the fingerprints of the sources that make a
    trained model (``model``, the model cache's) and a run (``run``, an experiment's resume)
    (``code_fingerprint``): unlike the commit, they hold for an uncommitted edit too.
    ``torch_threads``: torch's intra-op threads in this process
    now (None if it never loaded torch; training does not use torch). ``training_kernel``:
    the settings that make a training the same bits on every x86-64 CPU. ``openblas_core``:
    numpy's BLAS kernel set, ``numpy_simd`` its SIMD targets: information, the simulation's
    bits do not depend on them (``plant_arithmetic``)."""
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch is not None else None
    code = {"model": fingerprint(code_modules(MODEL_ROOTS)), "run": fingerprint(code_modules(RUN_ROOTS))}
    return {**_static(), "code": code, "torch_threads": threads, "training_kernel": training_kernel(),
            "plant_arithmetic": plant_arithmetic(), "openblas_core": openblas_core(), "numpy_simd": numpy_simd(),
            "env": {k: os.environ[k] for k in ENV_KEYS if k in os.environ}}
