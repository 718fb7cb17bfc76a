"""The same numbers on every x86-64 CPU: a tiny whole pipeline (collect, train, execute,
``tests/support/portable_pipeline.py``, ``testbed run``'s code path) and the golden training
make the bits whose hashes are fixed here under every OpenBLAS kernel set this machine can
run, glibc's libm without its AVX2/FMA variants and numpy's SIMD dispatch held to its
baseline (what CPUs of other types select). One subprocess per setting (a system test: the
variables act at library load), each in its own run directory; the numba kernels are the
same in all (``plant.kernel_cache``: one compiled cache per source, and numba's target does
not follow these variables)."""

import fcntl
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fedgrid.plant.kernel_cache import cache_dir
from tests.support import ROOT
from tests.system.test_training_bits import GOLDEN

PIPELINE = {  # tests/support/portable_pipeline.py's hashes (plant_arithmetic portable-v1)
    "data": "e25ea745a907309cedb00fb8378c944039ea2904f0c0f5ec10c17565417d92e4",
    "model": "bc9a9168945c60f725602112d7eaef898981ab49c698e01408d29657994fe960",
    "trajectory": "2d2446aeb35981e48452aed3d267ceb698b4185723431611fe4394b181d29eb3",
    "metrics": "97c4fd857f0083af513015ff68c079360f493a5e3aceee79d788ee9b2281bb5f",
    "golden_training": GOLDEN,
}
NO_AVX_LIBM = "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"
NUMPY_BASELINE = "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"  # numpy's dispatch targets above its X86_V2 baseline
CONTROLLED = ("OPENBLAS_CORETYPE", "GLIBC_TUNABLES", "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES")


def _has_avx512f() -> bool:
    return " avx512f" in Path("/proc/cpuinfo").read_text()


SETTINGS = {
    "default": {},
    "openblas_prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "openblas_haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "openblas_skylakex": {"OPENBLAS_CORETYPE": "SkylakeX"},
    "libm_without_avx2_fma": {"GLIBC_TUNABLES": NO_AVX_LIBM},
    "numpy_baseline_simd": {"NPY_DISABLE_CPU_FEATURES": NUMPY_BASELINE},
    "all_three_at_baseline": {"OPENBLAS_CORETYPE": "Prescott", "GLIBC_TUNABLES": NO_AVX_LIBM,
                              "NPY_DISABLE_CPU_FEATURES": NUMPY_BASELINE},
}


def _pipeline(out: Path, setting: dict) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in CONTROLLED}
    env.update(setting)
    return subprocess.run([sys.executable, str(ROOT / "tests" / "support" / "portable_pipeline.py"), str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=150, stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def warm_kernels(tmp_path_factory):
    """One process compiles the kernels for these sources (a fresh clone, or after an edit of
    plant/ or agents/) while the others wait, instead of every worker compiling them at once:
    the tests then run on a warm numba cache."""
    d = cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    with open(d / "portable_pipeline.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (d / "portable_pipeline.warm").exists():
            r = _pipeline(tmp_path_factory.mktemp("warm") / "run", {})
            assert r.returncode == 0, r.stderr[-3000:]
            (d / "portable_pipeline.warm").touch()


@pytest.mark.parametrize("setting", sorted(SETTINGS))
def test_the_pipeline_and_the_golden_training_make_the_fixed_bits(setting, tmp_path, warm_kernels):
    if setting == "openblas_skylakex" and not _has_avx512f():
        pytest.skip("OpenBLAS's SkylakeX kernels need AVX-512 (no avx512f in /proc/cpuinfo)")
    r = _pipeline(tmp_path / "run", SETTINGS[setting])
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    moved = [k for k in PIPELINE if got[k] != PIPELINE[k]]
    assert not moved, f"{setting}: {moved} moved: {got}"
