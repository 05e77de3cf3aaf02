"""What an episode's numbers depend on besides its settings and seed: the machine class.

The closed loop is chaotic: a last-bit difference in one step grows into another trajectory.
Two CPU-dependent choices made at run time decide such last bits:

* numpy's SIMD dispatch: with AVX-512 (numpy's ``X86_V4`` target) numpy computes float64
  ``exp``, ``log``, ``sin``, ``cos``, ``arctan2`` and ``power`` with vector kernels whose last bit
  may differ from the scalar ones (numpy's docs, "CPU/SIMD optimizations"; these functions
  are accurate to a few ULP, not correctly rounded);
* OpenBLAS's kernel, chosen per CPU (``OPENBLAS_CORETYPE`` overrides it): matrix products
  and small solves sum in another order.

Library versions matter as well. `platform_info` reads all of these once per process and
`machine_class` hashes them: two machines of one class give bit-identical records for the same
settings and seed, whatever the executor; across classes individual episodes may differ while
the statistics of many runs agree (the replay tests check both).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import platform
from typing import Any

# the numerical libraries an episode's record depends on
NUMERIC_PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "python-fcl", "shapely", "osqp",
                    "clarabel", "cvxpy", "casadi")
CLASS_FIELDS = ("simd", "blas", "libc", "svml", "libraries")  # what the class hash covers


def _simd() -> list[str]:
    """numpy's baseline and the dispatch targets this CPU runs (e.g. X86_V2, X86_V3)."""
    try:
        from numpy._core._multiarray_umath import (  # numpy >= 2
            __cpu_baseline__,
            __cpu_dispatch__,
            __cpu_features__,
        )
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import (  # type: ignore[no-redef]
            __cpu_baseline__,
            __cpu_dispatch__,
            __cpu_features__,
        )
    return list(__cpu_baseline__) + [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]


def _blas() -> list[str]:
    """Each loaded BLAS as 'library version core' (numpy's and scipy's; numba uses scipy's)."""
    import numpy  # noqa: F401 - load the BLAS libraries before asking
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_info

    return sorted(f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')}"
                  for i in threadpool_info() if i.get("user_api") == "blas")


def _svml() -> bool:
    """Whether numba vectorizes math with Intel's SVML (it does when icc_rt is installed)."""
    try:
        from numba.core import config
    except ImportError:
        return False
    return bool(getattr(config, "USING_SVML", False))


def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def platform_info() -> dict[str, Any]:
    """This process's machine class and what it is made of (read once per process)."""
    info: dict[str, Any] = {
        "cpu": cpu_name(), "machine": platform.machine(), "simd": _simd(), "blas": _blas(),
        "libc": " ".join(platform.libc_ver()).strip(), "svml": _svml(),
        "libraries": {p: _version(p) for p in NUMERIC_PACKAGES},
    }
    info["class"] = machine_class(info)
    return info


def machine_class(info: dict[str, Any]) -> str:
    """A short hash of the fields of `info` that an episode's numbers depend on."""
    core = {k: info.get(k) for k in CLASS_FIELDS}
    text = json.dumps(core, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def cpu_name() -> str:
    """The CPU's model name (Linux /proc/cpuinfo), else what `platform` reports."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"
