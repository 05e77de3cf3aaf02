"""The warm Ray worker of `ray_pool`: an actor kept between sweeps on a cluster, held by one
driver at a time. Only the standard library is imported at module level, after `ray_worker`
(which pins the worker's BLAS threads before numpy is loaded)."""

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

from coord.experiments.executors.ray_worker import episode, prime
from coord.experiments.executors.task import GRACE_S

LEASE_S = 10.0  # a driver that sends nothing for this long loses its claim on a warm worker
VERSIONED = ("numpy", "scipy", "numba", "clarabel", "osqp", "cvxpy", "casadi", "python-fcl",
             "shapely")


def code_root() -> Path:
    """The directory of the coord package this process imports (without importing it)."""
    from importlib import util

    spec = util.find_spec("coord")
    return Path(next(iter(spec.submodule_search_locations or [])))  # type: ignore[union-attr]


def code_fingerprint(root: Path | None = None) -> str:
    """A hash of the coord code at `root` (default: `code_root()`), Python and the numerical
    libraries' versions: what an episode's record depends on besides its task. A warm worker
    serves only drivers with the same fingerprint."""
    from importlib import metadata

    root = code_root() if root is None else root
    digest = hashlib.sha256(sys.version.encode())
    for name in VERSIONED:
        try:
            digest.update(f"{name}={metadata.version(name)};".encode())
        except metadata.PackageNotFoundError:
            digest.update(f"{name}=-;".encode())
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def _stamp(root: Path) -> tuple[tuple[str, int, int], ...]:
    """Names, sizes and modification times of the code's files: cheap to take, changed by
    any edit (`code_fingerprint` confirms)."""
    return tuple((str(p), st.st_size, st.st_mtime_ns)
                 for p in sorted(root.rglob("*.py")) for st in [p.stat()])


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
    """A Ray actor (detached, no CPU reserved) that keeps coord imported and numba's kernels
    loaded between sweeps. One driver at a time holds it (`Lease`): `claim` and `episode` take
    the lease, `release` gives it back. The holder's `life` (an object the driver owns) tells
    when the driver is gone: the lease is given back at once, and an episode still running for
    it ends with this worker. It ends itself once idle for `idle_s` (the last claim's) and held
    by no driver; 2 `GRACE_S` past an episode's timeout (stuck where the watchdog cannot
    reach); and once the code on disk differs from the code it started with (a module it has
    not imported yet would be read from there). Its methods run in the actor's main thread,
    so `run_task`'s watchdog works here."""

    def __init__(self, token: str, fingerprint: str, idle_s: float) -> None:
        prime()
        self.lock = threading.Lock()  # lease, holder and the decision to end, with `_watch`
        self.lease = Lease()
        self.lease.take(token)
        self.life: tuple[str, Any] | None = None  # (holder, an object the holder owns)
        self.root = code_root()
        self.stamp, self.fingerprint = _stamp(self.root), code_fingerprint(self.root)
        self.expected = fingerprint
        self.idle_s = idle_s
        self.last = time.monotonic()
        self.stop_at = math.inf  # while an episode runs: when this worker ends itself
        self.stale = False   # the code on disk changed: end now
        self.ending = False  # `_watch` decided to end this worker: serve no one
        threading.Thread(target=self._watch, name="coord-warm-watch", daemon=True).start()

    def _current(self) -> bool:
        """Whether the code on disk is still the code this worker started with."""
        if not self.stale and _stamp(self.root) != self.stamp:
            self.stale = code_fingerprint(self.root) != self.fingerprint
            self.stamp = _stamp(self.root)
        return not self.stale

    def _take(self, token: str) -> bool:
        return not self.ending and self.lease.take(token)

    def claim(self, token: str, idle_s: float, life: list[Any]) -> bool:
        """Hold this worker for `token` (alive while `life[0]` is); once given back, it
        waits `idle_s` for the next driver. A sweep's driver claims its workers before it
        sends episodes, so the code is checked here (a code edit during a sweep is the
        same hazard under every executor)."""
        with self.lock:
            self.last = time.monotonic()
            if not self._current() or not self._take(token):
                return False
            self.idle_s, self.life = idle_s, (token, life[0])
            return True

    def release(self, token: str) -> None:
        with self.lock:
            self.last = time.monotonic()
            self.lease.give_back(token)
            if self.life is not None and self.life[0] == token:
                self.life = None

    def episode(self, token: str, task: Any, timeout: float | None) -> dict[str, Any] | None:
        """The episode's record, or None if another driver holds this worker (the driver
        runs the episode elsewhere)."""
        with self.lock:
            if not self._take(token):
                return None
            self.stop_at = math.inf if timeout is None else (time.monotonic() + timeout
                                                             + 2 * GRACE_S)
        try:
            if self.fingerprint != self.expected:
                from coord.experiments.executors.task import FAILED, failure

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
            life = self.life
            if life is not None and not _owner_alive(ray, life[1]):
                with self.lock:
                    if self.stop_at != math.inf:
                        os._exit(1)  # an episode whose driver is gone: no one reads it
                    self.lease.give_back(life[0])
                    if self.life is life:
                        self.life = None
            now = time.monotonic()
            if now > self.stop_at:
                os._exit(1)  # stuck past the driver's own deadline: nothing else can stop it
            with self.lock:  # idle: no episode running, no driver holding it
                self.ending = self.stop_at == math.inf and (
                    self.stale or (now - self.last > self.idle_s and not self.lease.held()))
            if self.ending:
                ray.kill(ray.get_runtime_context().current_actor, no_restart=True)
                return


def _owner_alive(ray: Any, ref: Any) -> bool:
    """Whether the process that owns the object `ref` is alive (Ray tells a borrower)."""
    try:
        ray.get(ref, timeout=10)
    except ray.exceptions.GetTimeoutError:
        return True
    except ray.exceptions.RayError:  # OwnerDiedError, ObjectLostError
        return False
    return True
