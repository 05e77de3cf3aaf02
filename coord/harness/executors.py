"""Executors: run resolved episodes (`episodes.Task`) and hand their records back to the driver.

Only the driver writes the store; an executor yields ``(task, record)`` as episodes finish, in
any order. `run_task` is what every worker runs: it never raises for an episode's own error, it
returns a record with outcome "failed" (and its error) or "timeout". Executors, by name:

* ``serial``: in the driver's process. The timeout is a SIGALRM watchdog, so it interrupts
  Python code; a call stuck inside a C extension is interrupted when it returns.
* ``process``: a pool of forked worker processes that the driver owns. Each worker has the same
  watchdog; a worker still busy `GRACE_S` after its episode's timeout is killed and replaced
  (hard timeout). Workers die with the driver (PR_SET_PDEATHSIG on Linux, and a parent watch).
* ``ray``: one Ray task per episode (`executors_ray`), its start-up overlapped with the
  driver's work when run in a `session`.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from multiprocessing.connection import wait as mp_wait
from typing import TYPE_CHECKING, Any, Protocol

from coord.errors import CoordError

if TYPE_CHECKING:
    from coord.harness.episodes import Task
# the simulator is imported where an episode runs: choosing an executor (and starting Ray
# in the background) comes before the driver's heavy imports

DEFAULT_TIMEOUT_S = 7200.0  # CBF-MPC on dense Table II runs ~20 min per episode on 2 cores
GRACE_S = 5.0  # a worker this long past its episode's timeout is killed
FAILED, TIMEOUT = "failed", "timeout"


class EpisodeTimeout(Exception):
    """Raised inside an episode by the watchdog."""


def failure(outcome: str, error: str) -> dict[str, Any]:
    """The record of an episode that produced no result."""
    return {"outcome": outcome, "error": error[-2000:]}


def raised(what: str, exc: BaseException) -> dict[str, Any]:
    """The failure record of an episode whose `what` raised `exc` (its first line)."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    return failure(FAILED, f"{what}: {type(exc).__name__}: {text}")


@contextmanager
def watchdog(seconds: float | None):
    """Raise EpisodeTimeout in this thread after `seconds` (main thread only; else a no-op).
    Yields a dict whose "fired" is True once it fired (library code may re-raise the
    exception as another type)."""
    state = {"fired": False}
    usable = (seconds is not None and hasattr(signal, "setitimer")
              and threading.current_thread() is threading.main_thread())
    if not usable:
        yield state
        return

    def fire(signum: int, frame: Any) -> None:
        state["fired"] = True
        raise EpisodeTimeout(f"episode exceeded the timeout of {seconds:g} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield state
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_task(task: Task, timeout: float | None) -> dict[str, Any]:
    """Run one resolved episode; its errors and timeout become its record."""
    from coord import config
    from coord.controllers import base as controllers
    from coord.harness.provenance import platform_info
    from coord.sim.loop import run_episode

    state = {"fired": False}
    try:
        with watchdog(timeout) as state:
            built = config.as_dict(controllers.make_controller(task.method,
                                                               task.method_params).cfg)
            if built != task.config:  # e.g. a cluster node with another coord version
                return failure(FAILED, "the controller config resolves differently in this "
                               f"worker: {built} != {task.config}")
            record = run_episode(task.scenario, task.method, task.seed,
                                 task.method_params).record
            return {**record, "platform": platform_info()}
    except Exception as exc:  # noqa: BLE001 - one broken episode must not end the sweep
        if state["fired"] or isinstance(exc, EpisodeTimeout):
            return failure(TIMEOUT, f"episode exceeded the timeout of {timeout:g} s")
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" at {tb[-1].filename}:{tb[-1].lineno}" if tb else ""
        return failure(FAILED, f"{type(exc).__name__}: {exc}{where}")


def _warm_one(task: Task) -> None:
    from coord.sim.loop import run_episode

    try:
        short = dataclasses.replace(task.scenario, t_max=task.scenario.dt)
        run_episode(short, task.method, task.seed, task.method_params)
    except Exception:  # noqa: BLE001,S110 - the sweep records it properly
        pass


def warm_up(tasks: list[Task], timeout: float | None = DEFAULT_TIMEOUT_S,
            in_process: bool = False) -> None:
    """Run one step of each method's first episode in a child process (killed after
    `timeout`), so numba's on-disk caches are written before workers compile at once.
    `in_process`: in this process instead (the watchdog's timeout), for a driver whose other
    threads make forking unsafe."""
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    seen: set[tuple[str, str]] = set()
    for task in tasks:
        family = getattr(task.scenario, "family", "")
        if (task.method, family) in seen:
            continue
        seen.add((task.method, family))
        if in_process:
            with contextlib.suppress(EpisodeTimeout), watchdog(timeout):
                _warm_one(task)
            continue
        child = ctx.Process(target=_warm_one, args=(task,), daemon=True)
        child.start()
        child.join(timeout)
        if child.is_alive():
            child.kill()
            child.join()


class Executor(Protocol):
    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict[str, Any]]]: ...


@contextmanager
def session(executor: Executor) -> Iterator[Executor]:
    """One session of `executor` for several sweeps: its optional `start` is called first
    (to overlap its start-up with the sweeps' own work) and `close` at the end."""
    start, close = getattr(executor, "start", None), getattr(executor, "close", None)
    if start is not None:
        start()
    try:
        yield executor
    finally:
        if close is not None:
            close()


class SerialExecutor:
    """Episodes one after another in this process."""

    def __init__(self, timeout: float | None = DEFAULT_TIMEOUT_S, **_: Any) -> None:
        self.timeout = timeout

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict[str, Any]]]:
        for task in tasks:
            yield task, run_task(task, self.timeout)


def _die_with_parent(parent: int) -> None:
    """Make this worker exit when the process `parent` is gone, whatever killed it."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(1)


def _worker_main(conn: Any, parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the driver handles interrupts
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent)
    while True:
        try:
            item = conn.recv()
        except EOFError:
            return
        if item is None:
            return
        task, timeout = item
        conn.send(run_task(task, timeout))


class _Worker:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.task: Task | None = None
        self.deadline = float("inf")
        self.tries = 0

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(timeout=5)
        self.conn.close()


class ProcessExecutor:
    """A pool of `workers` processes, one episode per worker at a time."""

    warm = True  # the driver compiles numba kernels first (the forked workers inherit them)

    def __init__(self, workers: int = 2, timeout: float | None = DEFAULT_TIMEOUT_S,
                 **_: Any) -> None:
        self.workers, self.timeout = workers, timeout

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict[str, Any]]]:
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        source = iter(tasks)
        pool = [_Worker(ctx) for _ in range(self.workers)]
        retry: list[tuple[Task, int]] = []
        hard = None if self.timeout is None else self.timeout + GRACE_S
        try:
            exhausted = False
            while True:
                for i, w in enumerate(pool):
                    if w.task is None and not exhausted:
                        item = retry.pop() if retry else (next(source, None), 0)
                        if item[0] is None:
                            exhausted = True
                            break
                        w.task, w.tries = item
                        w.deadline = time.monotonic() + hard if hard else float("inf")
                        w.conn.send((w.task, self.timeout))
                busy = [w for w in pool if w.task is not None]
                if not busy:
                    return
                wait_s = max(0.0, min(w.deadline for w in busy) - time.monotonic())
                ready = set(mp_wait([w.conn for w in busy] + [w.proc.sentinel for w in busy],
                                    timeout=min(wait_s, 3600.0)))
                for i, w in enumerate(pool):
                    if w.task is None:
                        continue
                    task = w.task
                    if w.conn in ready:
                        try:
                            record = w.conn.recv()
                        except (EOFError, OSError):
                            record = None
                        if record is not None:
                            w.task = None
                            yield task, record
                            continue
                    if w.proc.sentinel in ready or not w.proc.is_alive():
                        code = w.proc.exitcode
                        w.kill()
                        pool[i] = _Worker(ctx)
                        if w.tries < 1:
                            retry.append((task, w.tries + 1))
                        else:
                            yield task, failure(FAILED, f"worker died (exit code {code}) twice")
                    elif time.monotonic() > w.deadline:
                        w.kill()
                        pool[i] = _Worker(ctx)
                        yield task, failure(TIMEOUT, f"episode exceeded the timeout of "
                                            f"{self.timeout:g} s (worker killed)")
        finally:
            for w in pool:
                w.kill()


_EXECUTORS: dict[str, Callable[..., Executor]] = {}


def register(name: str, factory: Callable[..., Executor]) -> None:
    """Make an executor available to `coord sweep --executor NAME`; duplicates are refused."""
    if name in _EXECUTORS:
        raise ValueError(f"executor {name!r} is already registered")
    _EXECUTORS[name] = factory


def names() -> list[str]:
    return sorted(_EXECUTORS)


def make_executor(name: str, *, jobs: int = 1, timeout: float | None = DEFAULT_TIMEOUT_S,
                  address: str | None = None, keep_warm: float = 0.0) -> Executor:
    """An executor by name (`--executor`); `keep_warm`: Ray's warm workers (`ray_pool`)."""
    if name not in _EXECUTORS:
        raise CoordError(f"unknown executor {name!r} (known: {', '.join(names())})",
                         field="--executor")
    return _EXECUTORS[name](workers=jobs, timeout=timeout, address=address,
                            keep_warm=keep_warm)


def _ray(**kwargs: Any) -> Executor:
    from coord.harness.executors_ray import RayExecutor  # Ray is an optional extra

    return RayExecutor(**kwargs)


register("serial", SerialExecutor)
register("process", ProcessExecutor)
register("ray", _ray)
