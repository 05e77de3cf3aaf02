"""Parallel NLP solves for CBF-MPC: the robots' independent NLPs of one step on several cores.

casadi holds the GIL while a solver runs, so Python threads do not overlap solves; IPOPT with
MUMPS is not safe to call from several threads of one process either. A `SolvePool` therefore
forks worker processes after the controller has built its NLPs: each worker inherits the built
solvers (no rebuild, one solver instance per process) and runs `run_attempts`, the same code
the serial path runs, on the arguments the controller sends, so a solve gives the same result
bit for bit whichever process runs it (IPOPT keeps no state between calls).

How many processes: the environment variable `COORD_NLP_WORKERS` (a positive integer, or
`auto`, the default). `auto` is one per usable core (at most one per robot) in a process of
its own, and 1 (serial, no pool) inside a worker process of a parallel executor, whose
episodes already use the cores (`coord sweep --jobs N`; a Ray worker sets 1 itself). It is an execution setting like
`--jobs`: not part of the controller config, since it does not change what is computed. A
daemonic process (which may not start processes) always solves in turn.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections import deque
from multiprocessing.connection import Connection, wait
from typing import Any

from coord.errors import CoordError

ENV = "COORD_NLP_WORKERS"


def worker_count(n_robots: int) -> int:
    """The number of solver processes for an episode of `n_robots` robots (see above)."""
    raw = os.environ.get(ENV, "auto").strip().lower()
    if raw == "auto":
        if mp.parent_process() is not None or "fork" not in mp.get_all_start_methods():
            return 1
        cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                 else os.cpu_count() or 1)
        return max(1, min(cores, n_robots))
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise CoordError(f"must be a positive integer or 'auto', got {raw!r}", field=ENV)
    if mp.current_process().daemon:  # a daemonic process may not start processes
        return 1
    return min(n, max(n_robots, 1))


def run_attempts(prob: Any, attempts: list[tuple[str, dict]]) -> dict[str, Any]:
    """Solve `prob` with each (solver kind, arguments) in turn until one succeeds: the last
    outcome, the iterations of all attempts, the kinds tried, wall and CPU time."""
    t0, c0 = time.perf_counter(), time.process_time()
    iters, tried = 0, []
    for kind, args in attempts:
        out = prob.backend.solve(prob.solvers[kind], args, prob)
        iters += out.iterations
        tried.append(kind)
        if out.ok:
            break
    return {"out": out, "iterations": iters, "attempts": tried,
            "solve_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def _serve(conn: Connection, problems: list[Any], inherited: list[Connection]
           ) -> None:  # pragma: no cover (child)
    for other in inherited:  # the controller's ends: only the controller may hold them, so
        other.close()  # that its death (any signal) reaches this process as EOF
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                return
            i, attempts = msg
            conn.send((i, run_attempts(problems[i], attempts)))
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        return  # the controller is gone (closed, interrupted or timed out mid-step)


class SolvePool:
    """`workers` forked processes, each holding `problems` (robot i's NLP is problems[i]).

    `submit` hands robot i's attempts to an idle worker (or queues them), `results` waits for
    every submitted robot and returns {robot: run_attempts result}."""

    def __init__(self, problems: list[Any], workers: int):
        ctx = mp.get_context("fork")
        self.idle: list[Connection] = []
        self.procs = []
        for _ in range(workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(child, problems, [*self.idle, parent]),
                               daemon=True)
            proc.start()
            child.close()
            self.idle.append(parent)
            self.procs.append(proc)
        self.conns = list(self.idle)
        self.queue: deque = deque()
        self.busy: dict[Connection, int] = {}
        self.done: dict[int, dict[str, Any]] = {}

    @property
    def workers(self) -> int:
        return len(self.procs)

    def submit(self, i: int, attempts: list[tuple[str, dict]]) -> None:
        self.queue.append((i, attempts))
        self._collect(block=False)
        self._dispatch()

    def _dispatch(self) -> None:
        while self.idle and self.queue:
            conn = self.idle.pop()
            job = self.queue.popleft()
            try:
                conn.send(job)
            except OSError:  # BrokenPipeError: the process died while idle
                raise RuntimeError(f"a CBF-MPC solver process died before solving robot "
                                   f"{job[0]}") from None
            self.busy[conn] = job[0]

    def _collect(self, block: bool) -> None:
        if not self.busy:
            return
        for conn in wait(list(self.busy), timeout=None if block else 0):
            try:
                i, res = conn.recv()
            except EOFError:
                raise RuntimeError(f"a CBF-MPC solver process died solving robot "
                                   f"{self.busy[conn]}") from None
            del self.busy[conn]
            self.done[i] = res
            self.idle.append(conn)

    def results(self) -> dict[int, dict[str, Any]]:
        while self.queue or self.busy:
            self._dispatch()
            self._collect(block=True)
        done, self.done = self.done, {}
        return done

    def close(self) -> None:
        for conn in self.conns:
            try:
                conn.send(None)
                conn.close()
            except OSError:
                pass
        for proc in self.procs:
            proc.join(timeout=1.0)
            if proc.is_alive():
                proc.kill()
        self.procs, self.conns, self.idle = [], [], []

    def __del__(self) -> None:
        if self.procs:
            self.close()
