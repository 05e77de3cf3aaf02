"""The machine class a record names: what its numbers depend on, read where it ran."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from coord.experiments.provenance import CLASS_FIELDS, machine_class, platform_info

SNIPPET = ("import json; from coord.experiments.provenance import platform_info; "
           "print(json.dumps(platform_info()))")


def _info_in_child(**env: str) -> dict:
    out = subprocess.run([sys.executable, "-c", SNIPPET], env={**os.environ, **env},
                         capture_output=True, text=True, check=True, timeout=120).stdout
    return json.loads(out.splitlines()[-1])


def test_the_class_is_stable_and_covers_only_what_numbers_depend_on():
    info = platform_info()
    assert _info_in_child()["class"] == info["class"] == machine_class(info)
    assert machine_class({**info, "cpu": "another model name"}) == info["class"]
    for field in CLASS_FIELDS:
        assert machine_class({**info, field: "other"}) != info["class"], field


def test_another_blas_kernel_is_another_class():
    mine = platform_info()
    other = _info_in_child(OPENBLAS_CORETYPE="Prescott")
    if other["blas"] == mine["blas"]:
        pytest.skip("this machine's OpenBLAS already runs the Prescott kernel")
    assert other["class"] != mine["class"] and other["simd"] == mine["simd"]


def test_another_simd_level_is_another_class():
    mine = platform_info()
    baseline = pytest.importorskip("numpy._core._multiarray_umath").__cpu_baseline__
    if "X86_V3" not in mine["simd"] or "X86_V3" in baseline:
        pytest.skip("numpy dispatches no X86_V3 kernels here, or they are its baseline")
    other = _info_in_child(NPY_DISABLE_CPU_FEATURES="X86_V3 X86_V4 AVX512_ICL AVX512_SPR")
    assert "X86_V3" not in other["simd"] and other["class"] != mine["class"]
