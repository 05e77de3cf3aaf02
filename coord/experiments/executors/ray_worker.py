"""What a Ray worker runs for `executors_ray`: episodes, and a priming task that imports coord
(also for the warm workers of `warm_worker`).

Importing this module pins the BLAS thread counts of the worker (``ENV``) before numpy is
loaded, so a worker gets one BLAS thread without a job runtime_env (a runtime_env makes Ray
start fresh workers for the job, ~1-2 s more per sweep) and whatever environment the cluster
was started with. Only the standard library is imported at module level.
"""

from __future__ import annotations

import os
import sys
from typing import Any

ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

# the variables each BLAS reads, first set one wins (OpenBLAS, MKL)
CHAINS = (("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS"),
          ("MKL_NUM_THREADS", "OMP_NUM_THREADS"))


def _one_thread(env: dict[str, str]) -> bool:
    return all(next((env[k] for k in chain if k in env), None) == "1" for chain in CHAINS)


# numpy reads the thread counts when it is loaded: pinned if it was not loaded before us
PINNED = "numpy" not in sys.modules or _one_thread(dict(os.environ))
os.environ.update(ENV)
# the worker is one of the executor's CPUs: CBF-MPC solves its robots in turn here
os.environ["COORD_NLP_WORKERS"] = "1"  # coord.controllers.cbf_mpc.pool.ENV


def prime() -> int:
    """Import what an episode needs (numba, numpy, the controllers); the worker's pid."""
    import coord.controllers
    import coord.experiments.executors.task
    import coord.sim.loop  # noqa: F401

    return os.getpid()


def episode(task: Any, timeout: float | None) -> dict[str, Any]:
    """One episode's record (`executors.run_task`)."""
    from coord.experiments.executors.task import FAILED, failure, run_task

    if not PINNED:
        return failure(FAILED, "numpy was loaded in this Ray worker before its BLAS thread "
                       f"counts could be set to {ENV}; start the cluster with them set")
    return run_task(task, timeout)
