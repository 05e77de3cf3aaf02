"""The Ray executor: one Ray task per episode, results handed to the driver as they arrive.

At most one task per cluster CPU is in flight, so a task starts about when it is submitted and
the driver's deadline (the episode timeout plus `GRACE_S`) measures its run; a task past it is
cancelled (force) and recorded as a timeout. A task whose worker dies (a node lost) is retried
by Ray (`MAX_RETRIES`); the driver stores a result only once, when it gets it. The workers get
``OPENBLAS_NUM_THREADS=1`` (Ray sets only the OpenMP count; a local Ray inherits it from the
driver's environment at start-up, a cluster gets it in the job's runtime_env) and run the watchdog of
`run_task` as well. Every node needs the same coord installed (the task carries the resolved
episode, not file paths; a worker whose config resolves differently records a failure).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Iterator
from typing import Any

from coord.errors import CoordError
from coord.harness.episodes import Task
from coord.harness.executors import FAILED, GRACE_S, TIMEOUT, failure, run_task

MAX_RETRIES = 3
ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise CoordError("the ray executor needs Ray: pip install 'coord[ray]'",
                         field="--executor") from None
    return ray


def _episode(task: Task, timeout: float | None) -> dict[str, Any]:
    return run_task(task, timeout)


class RayExecutor:
    """Episodes as Ray tasks on the cluster at `address` (None: a local Ray started here)."""

    warm = True  # numba caches written by the driver before workers compile at once

    def __init__(self, address: str | None = None, timeout: float | None = None,
                 workers: int | None = None, **_: Any) -> None:
        self.address, self.timeout = address, timeout
        self.num_cpus = workers if address is None and workers and workers > 1 else None

    def _init(self, ray: Any) -> bool:
        if ray.is_initialized():
            return False
        # a local Ray's workers inherit the environment its start-up sees (a runtime_env costs
        # ~1 s more); a cluster's get it through the job's runtime_env
        saved = {k: os.environ.get(k) for k in ENV}
        try:
            if self.address is None:
                os.environ.update(ENV)
                ray.init(address="local", num_cpus=self.num_cpus, log_to_driver=False,
                         include_dashboard=False)
            else:
                ray.init(address=self.address, log_to_driver=False,
                         runtime_env={"env_vars": ENV})
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise CoordError(f"cannot start or reach Ray: {exc}".splitlines()[0],
                             field="--address" if self.address else "--executor") from None
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        return True

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict[str, Any]]]:
        ray = _import_ray()
        started = self._init(ray)
        remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(_episode)
        hard = None if self.timeout is None else self.timeout + GRACE_S
        in_flight: dict[Any, tuple[Task, float]] = {}
        source = iter(tasks)
        exhausted = False
        limit, checked = 1, -1e9
        try:
            while True:
                if time.monotonic() - checked > 5.0:  # nodes may join or leave
                    limit = max(1, int(ray.cluster_resources().get("CPU", 1)))
                    checked = time.monotonic()
                while not exhausted and len(in_flight) < limit:
                    task = next(source, None)
                    if task is None:
                        exhausted = True
                        break
                    deadline = time.monotonic() + hard if hard else float("inf")
                    in_flight[remote.remote(task, self.timeout)] = (task, deadline)
                if not in_flight:
                    return
                nearest = min(d for _, d in in_flight.values())
                wait_s = min(max(0.05, nearest - time.monotonic()), 1.0)
                ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=wait_s)
                for ref in ready:
                    task, _ = in_flight.pop(ref)
                    try:
                        record = ray.get(ref)
                    except Exception as exc:  # noqa: BLE001 - a lost worker, retries used up
                        record = failure(FAILED, f"Ray task failed: {type(exc).__name__}: "
                                         f"{str(exc).splitlines()[0] if str(exc) else ''}")
                    yield task, record
                now = time.monotonic()
                for ref, (task, deadline) in list(in_flight.items()):
                    if now > deadline:
                        ray.cancel(ref, force=True)
                        del in_flight[ref]
                        yield task, failure(TIMEOUT, f"episode exceeded the timeout of "
                                            f"{self.timeout:g} s (Ray task cancelled)")
        finally:
            for ref in in_flight:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
