"""What a Ray worker runs for `executors_ray`: episodes, a priming task that imports coord, and
the warm workers of `ray_pool` (actors kept between sweeps on a cluster).

Importing this module pins the BLAS thread counts of the worker (``ENV``) before numpy is
loaded, so a worker gets one BLAS thread without a job runtime_env (a runtime_env makes Ray
start fresh workers for the job, ~1-2 s more per sweep) and whatever environment the cluster
was started with. Only the standard library is imported at module level.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from coord.harness.executors import GRACE_S  # standard library only, as this module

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
    import coord.harness.executors
    import coord.sim.loop  # noqa: F401

    return os.getpid()


def episode(task: Any, timeout: float | None) -> dict[str, Any]:
    """One episode's record (`executors.run_task`)."""
    from coord.harness.executors import FAILED, failure, run_task

    if not PINNED:
        return failure(FAILED, "numpy was loaded in this Ray worker before its BLAS thread "
                       f"counts could be set to {ENV}; start the cluster with them set")
    return run_task(task, timeout)


# -- warm workers: Ray actors kept between sweeps on a cluster (`ray_pool`) -------------------
LEASE_S = 10.0  # a driver that sends nothing for this long loses its claim on a warm worker
VERSIONED = ("numpy", "scipy", "numba", "clarabel", "osqp", "cvxpy", "casadi", "python-fcl",
             "shapely")


def code_fingerprint(root: Path | None = None) -> str:
    """A hash of the coord code at `root` (default: the one this process imports), Python
    and the numerical libraries' versions: what an episode's record depends on besides its
    task. A warm worker serves only drivers with the same fingerprint."""
    from importlib import metadata, util

    if root is None:
        spec = util.find_spec("coord")
        root = Path(next(iter(spec.submodule_search_locations or [])))  # type: ignore[union-attr]
    digest = hashlib.sha256(sys.version.encode())
    for name in VERSIONED:
        try:
            digest.update(f"{name}={metadata.version(name)};".encode())
        except metadata.PackageNotFoundError:
            digest.update(f"{name}=-;".encode())
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


class Lease:
    """Which driver (a token) holds a warm worker, and until when."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.holder: str | None = None
        self.until = -math.inf

    def take(self, token: str, seconds: float = LEASE_S) -> bool:
        """Hold (or keep holding) for `seconds` more, unless another token holds it."""
        now = self.clock()
        if self.holder not in (None, token) and now < self.until:
            return False
        self.holder, self.until = token, now + seconds
        return True

    def give_back(self, token: str) -> None:
        if self.holder == token:
            self.holder, self.until = None, -math.inf

    def held(self) -> bool:
        return self.holder is not None and self.clock() < self.until


class WarmWorker:
    """A Ray actor (detached, one CPU) that keeps coord imported and numba's kernels loaded
    between sweeps. One driver at a time holds it (`Lease`): `claim` and `episode` take the
    lease, `release` gives it back. It ends itself once idle for `idle_s` (the last claim's)
    and held by no driver, or `GRACE_S` past an episode's timeout (an episode stuck where the watchdog cannot reach, its driver gone).
    Its methods run in the actor's main thread, so `run_task`'s watchdog works here."""

    def __init__(self, token: str, fingerprint: str, idle_s: float) -> None:
        prime()
        self.lease = Lease()
        self.lease.take(token)
        self.expected, self.fingerprint = fingerprint, code_fingerprint()
        self.idle_s = idle_s
        self.last = time.monotonic()
        self.stop_at = math.inf  # while an episode runs: when this worker ends itself
        self.stale = False  # the code on disk changed: end now
        self.ending = False  # the watch thread decided to end this worker
        self.lock = threading.Lock()  # that decision against a claim or an episode starting
        threading.Thread(target=self._watch, name="coord-warm-watch", daemon=True).start()

    def _current(self) -> bool:
        """Whether the code on disk is still the code this worker started with: a module it
        has not imported yet is read from there. If not, the worker ends itself."""
        if code_fingerprint() != self.fingerprint:
            self.stale = True  # the watch thread ends this worker
        return not self.stale

    def claim(self, token: str, idle_s: float) -> bool:
        """Hold this worker for `token`; once given back, it waits `idle_s` for the next."""
        self.last = time.monotonic()
        if not self._current() or not self._take(token):
            return False
        self.idle_s = idle_s
        return True

    def _take(self, token: str, timeout: float | None = None, start: bool = False) -> bool:
        with self.lock:
            if self.ending or not self.lease.take(token):
                return False
            if start:  # an episode: not idle until it ends
                self.stop_at = (math.inf if timeout is None
                                else time.monotonic() + timeout + 2 * GRACE_S)
            return True

    def release(self, token: str) -> None:
        self.last = time.monotonic()
        self.lease.give_back(token)

    def episode(self, token: str, task: Any, timeout: float | None) -> dict[str, Any] | None:
        """The episode's record, or None if another driver holds this worker or its code
        changed on disk (run the episode elsewhere)."""
        if not self._current() or not self._take(token, timeout, start=True):
            return None
        try:
            if self.fingerprint != self.expected:
                from coord.harness.executors import FAILED, failure

                return failure(FAILED, f"coord on this Ray node differs from the driver's "
                               f"(code fingerprint {self.fingerprint} != {self.expected})")
            return episode(task, timeout)
        finally:
            with self.lock:
                self.lease.take(token)
                self.stop_at, self.last = math.inf, time.monotonic()

    def _watch(self) -> None:
        import ray

        while True:
            time.sleep(0.5)
            now = time.monotonic()
            if now > self.stop_at:
                os._exit(1)  # stuck past the driver's own deadline: nothing else can stop it
            with self.lock:  # idle: no episode running, no driver holding it
                self.ending = self.stop_at == math.inf and (
                    self.stale or (now - self.last > self.idle_s and not self.lease.held()))
            if self.ending:
                ray.kill(ray.get_runtime_context().current_actor, no_restart=True)
                return
