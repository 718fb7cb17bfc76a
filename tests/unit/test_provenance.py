"""Every run directory records what produced it."""

import json
import subprocess

from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.runs.code_fingerprint import MODEL_ROOTS, RUN_ROOTS, code_modules, fingerprint
from fedgrid.testbed.runs.pipeline import run_to_dir
from fedgrid.testbed.runs.provenance import provenance
from tests.support import ROOT


def test_provenance_names_the_code_the_packages_and_the_machine():
    p = provenance()
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert p["fedgrid"]["commit"] == head and isinstance(p["fedgrid"]["dirty"], bool)
    assert p["fedgrid"]["version"] and p["packages"]["numpy"] and p["packages"]["torch"].startswith("2.13")
    assert p["python"]["version"].count(".") == 2 and p["os"]["system"]
    assert p["cpu"]["logical_cpus"] >= 1 and p["cpu"]["model"] and p["training_kernel"]["threads"] == 1
    assert p["training_kernel"]["fastmath"] is False and p["training_kernel"]["subnormals"] is True
    assert p["openblas_core"] is None or p["openblas_core"].isidentifier()
    arith = p["plant_arithmetic"]  # the simulation's bits do not follow the BLAS core, libm or numpy's SIMD
    assert arith["name"] == "portable-v1" and arith["libm"] is False and arith["blas"] is None
    assert arith["fma_contraction"] is False and any("OPENBLAS_CORETYPE" in x for x in arith["independent_of"])
    assert isinstance(p["numpy_simd"], list)
    assert p["code"] == {"model": fingerprint(code_modules(MODEL_ROOTS)), "run": fingerprint(code_modules(RUN_ROOTS))}


def test_a_run_directory_has_its_provenance(tmp_path, model):
    sc = parse_scenario({"name": "prov", "plant": {"horizon": 1.0}, "grid": {"fault": "F2"}})
    run_to_dir(sc, tmp_path / "run", model)
    recorded = json.loads((tmp_path / "run" / "provenance.json").read_text())
    assert recorded["fedgrid"] == provenance()["fedgrid"] and recorded["cpu"] == provenance()["cpu"]
    assert recorded["code"] == provenance()["code"]
