"""The Ray executor: one Ray task per episode, results handed to the driver as they arrive.

Start-up is overlapped with the driver's own work: `start` (called by `coord sweep` before its
heavy imports) imports Ray in a background thread and, given an address, joins the cluster
and submits one priming task per cluster CPU (about 0.5 s), so Ray's workers start and import
coord while the driver imports, resolves episodes, checks the store and warms numba's caches
(in its own process: no fork beside Ray's threads). A local Ray is started only once a sweep has episodes
to run (`prepare`): a rerun with everything stored does not start one. Episodes are submitted
once the priming tasks are done. One Ray session serves every
experiment of a `coord sweep`; `close` ends it (a local Ray: its processes are stopped; a
cluster: the driver disconnects).

One task per cluster CPU runs and `QUEUED` more per CPU wait (so a worker that finishes takes
the next at once, while the driver stores the result); a waiting task counts as started when a
running one finishes, from when the driver's deadline (the episode timeout plus `GRACE_S`)
measures its run; a task past it is cancelled (force) and recorded as a timeout. A task whose worker dies (a node lost) is retried
by Ray (`MAX_RETRIES`); the driver stores a result only once, when it gets it. Workers pin
their BLAS threads themselves (`ray_worker`) and run the watchdog of `run_task` as well.
Every node needs the same coord installed (the task carries the resolved episode, not file
paths; a worker whose config resolves differently records a failure).
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import socket
import threading
import time
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any

from coord.errors import CoordError
from coord.experiments.executors.ray_pool import WarmPool
from coord.experiments.executors.ray_worker import ENV, episode, prime
from coord.experiments.executors.task import GRACE_S, TIMEOUT, failure, raised
from coord.experiments.plugins import pack

if TYPE_CHECKING:
    from coord.experiments.episodes import Task

MAX_RETRIES = 3
QUEUED = 1  # tasks waiting per CPU, so a worker starts its next episode at once
PRIME_WAIT_S = 120.0  # episodes are submitted after the priming tasks, or after this
REACH_S = 5.0  # how long a cluster address may take to accept a connection
__all__ = ["ENV", "MAX_RETRIES", "RayExecutor"]


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise CoordError("the ray executor needs Ray: pip install 'coord[ray]'",
                         field="--executor") from None
    return ray


class _NotMainThread(logging.Filter):
    """Drops Ray's note that ray.init in a thread leaves SIGTERM alone (coord handles it)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "SIGTERM handler is not set" not in record.getMessage()


class RayExecutor:
    """Episodes as Ray tasks on the cluster at `address` (None: a local Ray started here)."""

    warm_in_process = True  # the driver has Ray's threads: warm up without forking

    def __init__(self, address: str | None = None, timeout: float | None = None,
                 workers: int | None = None, keep_warm: float = 0.0, **_: Any) -> None:
        self.address, self.timeout = address, timeout
        self.keep_warm = keep_warm if address is not None else 0.0
        self.num_cpus = workers if address is None and workers and workers > 1 else None
        self._thread: threading.Thread | None = None
        self._go = threading.Event()      # start Ray (set by `prepare`, or at once)
        self._cancel = False
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._owned = False   # this executor called ray.init (and must call ray.shutdown)
        self._primes: list[Any] = []
        self._pool: WarmPool | None = None
        self.ray: Any = None

    @property
    def warm(self) -> bool:
        """Whether the driver writes numba's caches before workers compile at once: not when
        every worker is a warm one, which has its kernels loaded already."""
        return self._pool is None or self._pool.created > 0

    # -- the session -------------------------------------------------------------------------
    def start(self) -> None:
        """Begin the session in the background (idempotent): import Ray and, with an address,
        join the cluster and prime its workers; a local Ray waits for `prepare`."""
        if self._thread is None:
            self._cancel = False
            if self.address is not None:
                self._go.set()
            # Ray's processes die with the thread that started them (PR_SET_PDEATHSIG), so
            # it lives until `close`
            self._thread = threading.Thread(target=self._session, name="coord-ray",
                                            daemon=True)
            self._thread.start()
            if self.address is not None:
                # joined before the driver's own imports, which would slow Ray's import
                # (one GIL) and so the start of the workers that run beside them
                self._ready.wait()
                self._raise_error()  # an unreachable cluster: before any other work

    def prepare(self) -> None:
        """There are episodes to run: start (or join) Ray now, without waiting for it."""
        self.start()
        self._go.set()

    def _session(self) -> None:
        try:
            ray = self.ray = _import_ray()
            self._go.wait()
            if self._cancel:
                return
            if not ray.is_initialized():
                self._init(ray)
                self._owned = True
            if self.keep_warm > 0:
                self._pool = WarmPool(ray, self.timeout, self.keep_warm)
                self._pool.open()
            else:
                cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
                remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(prime)
                self._primes = [remote.remote() for _ in range(cpus)]
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread in `_join`
            self._error = exc
        finally:
            self._ready.set()
        self._stop.wait()

    def _init(self, ray: Any) -> None:
        if self.address is not None:
            _reachable(self.address)
        note = _NotMainThread()
        logging.getLogger("ray").addFilter(note)
        for handler in logging.getLogger("ray").handlers:
            handler.addFilter(note)
        try:
            if self.address is None:
                ray.init(address="local", num_cpus=self.num_cpus, log_to_driver=False,
                         include_dashboard=False)
            else:
                ray.init(address=self.address, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise CoordError(f"cannot start or reach Ray: {exc}".splitlines()[0],
                             field="--address" if self.address else "--executor") from None

    def _join(self) -> Any:
        self.prepare()
        self._ready.wait()
        self._raise_error()
        if self._primes:  # workers started and coord imported: deadlines measure episodes
            self.ray.wait(self._primes, num_returns=len(self._primes), timeout=PRIME_WAIT_S)
            self._primes = []
        return self.ray

    def _raise_error(self) -> None:
        """Raise, here, what failed in the session's thread (the session ended first)."""
        if self._error is not None:
            error, self._error = self._error, None
            self.close()
            raise error

    def close(self) -> None:
        """End the session: stop a local Ray started here, or disconnect from a cluster."""
        if self._thread is None:
            return
        if not self._go.is_set():  # never needed: Ray is not started at all
            self._cancel = True
            self._go.set()
        self._ready.wait()
        ray, owned = self.ray, self._owned
        if self._pool is not None:
            self._pool.release()
            self._pool = None
        if owned and ray is not None and ray.is_initialized():
            if self.address is None:
                _stop_monitor_first(ray)
            ray.shutdown()
        self._stop.set()
        self._thread.join()
        self._thread, self._owned, self._primes, self._error = None, False, [], None
        for event in (self._go, self._ready, self._stop):
            event.clear()

    # -- the episodes ------------------------------------------------------------------------
    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict[str, Any]]]:
        source = iter(tasks)
        first = next(source, None)
        if first is None:  # nothing to run: Ray is not needed
            return
        session = self._thread is None  # not started by `coord sweep`: one session per run
        ray = self._join()
        try:
            yield from self._run(ray, itertools.chain([first], source))
        finally:
            if session:
                self.close()

    def _run(self, ray: Any, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict[str, Any]]]:
        if self._pool is not None:
            yield from self._pool.run(tasks)
            return
        remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(episode)
        hard = None if self.timeout is None else self.timeout + GRACE_S
        running: dict[Any, tuple[Task, float]] = {}  # one per CPU: started about now
        queued: dict[Any, Task] = {}  # next in line: a worker takes one as it finishes
        source = iter(tasks)
        exhausted = False
        limit, checked = 1, -1e9
        try:
            while True:
                if time.monotonic() - checked > 5.0:  # nodes may join or leave
                    limit = max(1, int(ray.cluster_resources().get("CPU", 1)))
                    checked = time.monotonic()
                while len(running) < limit and (queued or not exhausted):
                    if queued:
                        ref = next(iter(queued))
                        task = queued.pop(ref)
                    else:
                        task = next(source, None)
                        if task is None:
                            exhausted = True
                            break
                        ref = remote.remote(pack(task), self.timeout)
                    running[ref] = (task, time.monotonic() + hard if hard else float("inf"))
                while not exhausted and len(queued) < QUEUED * limit:
                    task = next(source, None)
                    if task is None:
                        exhausted = True
                        break
                    queued[remote.remote(pack(task), self.timeout)] = task
                if not running:
                    return
                nearest = min(d for _, d in running.values())
                wait_s = min(max(0.05, nearest - time.monotonic()), 1.0)
                ready, _ = ray.wait([*running, *queued], num_returns=1, timeout=wait_s)
                for ref in ready:
                    task = running.pop(ref)[0] if ref in running else queued.pop(ref)
                    try:
                        record = ray.get(ref)
                    except Exception as exc:  # noqa: BLE001 - a lost worker, retries used up
                        record = raised("Ray task failed", exc)
                    yield task, record
                now = time.monotonic()
                for ref, (task, deadline) in list(running.items()):
                    # one that ended in time while the driver was busy is read next
                    if now > deadline and not ray.wait([ref], timeout=0)[0]:
                        ray.cancel(ref, force=True)
                        del running[ref]
                        yield task, failure(TIMEOUT, f"episode exceeded the timeout of "
                                            f"{self.timeout:g} s (Ray task cancelled)")
        finally:  # on a cluster, free its CPUs; a local Ray started here is shut down next
            # (cancelling there too races replies in flight: Ray aborts on a task it no
            # longer tracks)
            for ref in [*running, *queued] if not self._owned else ():
                ray.cancel(ref, force=True)


def _reachable(address: str, timeout: float = REACH_S) -> None:
    """Refuse a HOST:PORT where nothing listens at once (`ray.init` waits for a GCS there for
    minutes); other forms (auto, ray://...) are left to Ray."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "//" in address:
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise CoordError(f"cannot reach Ray at {address}: {exc.strerror or exc}",
                         field="--address") from None


def _stop_monitor_first(ray: Any) -> None:
    """Stop the local Ray's autoscaler monitor while the GCS it reports to still runs:
    `ray.shutdown` stops the GCS first, and the monitor then takes its full 1 s grace
    period to die. Nothing happens where this Ray has no such process."""
    node = getattr(getattr(ray, "_private", None), "worker", None)
    node = getattr(node, "_global_node", None)
    kill = getattr(node, "kill_monitor", None)
    if kill is not None:
        with contextlib.suppress(Exception):  # ray.shutdown stops it anyway
            kill(check_alive=False)
