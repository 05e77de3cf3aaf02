"""What every worker runs: one resolved episode (`run_task`), its failure records and its
watchdog; the leaf every executor imports (serial, process and Ray alike).

`run_task` never raises for an episode's own error: it returns a record with outcome "failed"
(and its error) or "timeout"."""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing as mp
import signal
import threading
import traceback
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from coord.experiments.episodes import Task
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
    from coord.experiments import plugins
    from coord.experiments.run import run_episode

    state = {"fired": False}
    try:
        with watchdog(timeout) as state:
            task = plugins.unpack(task)  # a task from another process: its plugins first
            built = config.as_dict(controllers.make_controller(task.method,
                                                               task.method_params).cfg)
            if built != task.config:  # e.g. a cluster node with another coord version
                return failure(FAILED, "the controller config resolves differently in this "
                               f"worker: {built} != {task.config}")
            return run_episode(task.scenario, task.method, task.seed, task.method_params).record
    except Exception as exc:  # noqa: BLE001 - one broken episode must not end the sweep
        if state["fired"] or isinstance(exc, EpisodeTimeout):
            return failure(TIMEOUT, f"episode exceeded the timeout of {timeout:g} s")
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" at {tb[-1].filename}:{tb[-1].lineno}" if tb else ""
        return failure(FAILED, f"{type(exc).__name__}: {exc}{where}")


def _warm_one(task: Task) -> None:
    from coord.experiments.run import run_episode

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
