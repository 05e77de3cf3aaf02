"""The executors that run on this machine.

* ``serial``: in the driver's process. The timeout is a SIGALRM watchdog, so it interrupts
  Python code; a call stuck inside a C extension is interrupted when it returns.
* ``process``: a pool of forked worker processes that the driver owns. Each worker has the same
  watchdog; a worker still busy `GRACE_S` after its episode's timeout is killed and replaced
  (hard timeout). Workers die with the driver (PR_SET_PDEATHSIG on Linux, and a parent watch).
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from multiprocessing.connection import wait as mp_wait
from typing import TYPE_CHECKING, Any

from coord.experiments.executors.task import (
    DEFAULT_TIMEOUT_S,
    FAILED,
    GRACE_S,
    TIMEOUT,
    failure,
    run_task,
)

if TYPE_CHECKING:
    from coord.experiments.episodes import Task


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
                for w in pool:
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
