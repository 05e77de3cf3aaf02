"""Executors by name (`coord sweep --executor NAME`): ``serial`` and ``process``
(`executors.local`), ``ray`` (`executors.ray_executor`, loaded on use: Ray is an optional
extra). Only the driver writes the store; an executor yields ``(task, record)`` as episodes
finish, in any order."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from coord.errors import CoordError
from coord.experiments.executors.local import ProcessExecutor, SerialExecutor
from coord.experiments.executors.task import DEFAULT_TIMEOUT_S, Executor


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
    from coord.experiments.executors.ray_executor import RayExecutor  # Ray is an optional extra

    return RayExecutor(**kwargs)


register("serial", SerialExecutor)
register("process", ProcessExecutor)
register("ray", _ray)
