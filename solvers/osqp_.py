"""OSQP back-end ("osqp") through the direct ``osqp.OSQP`` API.

One native solver per problem shape ``(n, m)`` (the pattern is dense, see ``_common``),
kept in a small per-instance LRU cache; ``solve_batch`` is a loop of ``solve``. The
first QP of a shape pays ``setup`` (``build_time_s``); later ones call
``update(q, l, u, Px, Ax)`` (counted in ``solve_time_s``, ``build_time_s == 0.0``) and
OSQP warm-starts from the previous solution when ``settings.warm_start`` (the warm start
is reset to zero after a non-ok solve). Cones are UNSUPPORTED: replace them with
``solvers.polygon.replace_cones``.

On a cache hit the update and solve go to the wrapper's pybind core (``OSQP._solver``,
OSQP 1.x) when it is there: the same ``update_data_vec`` / ``update_data_mat`` / ``solve``
calls the wrapper makes, minus its per-call overhead (``constant()`` looked up by scanning
``dir()`` twice per ``update``, a copy of every info field per ``solve``), about 70 us of
a ~180 us call; otherwise the public ``update`` / ``solve``.

OSQP 1.1.3 prints "Polishing not needed - no active set detected at optimal point" (and
"ERROR in ..." lines for a non-convex P) through Python's ``sys.stdout`` even with
``verbose=False``; unless ``verbose``, setup/update/solve run under ``quiet_stdout``
(a ``sys.stdout`` swap, about 0.3 us).

Options beyond ``Settings``: ``check_termination = CHECK_TERMINATION`` and, when a requested
polish fails, up to ``POLISH_RETRIES`` continuations at a 10x tighter tolerance.

Status mapping (``info.status_val``): SOLVED -> SOLVED; SOLVED_INACCURATE ->
SOLVED_INACCURATE; PRIMAL_INFEASIBLE(_INACCURATE) -> PRIMAL_INFEASIBLE;
DUAL_INFEASIBLE(_INACCURATE) -> DUAL_INFEASIBLE; MAX_ITER_REACHED -> MAX_ITER;
TIME_LIMIT_REACHED -> TIME_LIMIT; NON_CVX (or a failed setup factorization) ->
INVALID_PROBLEM; other exceptions -> NUMERICAL_ERROR; UNSOLVED / SIGINT -> OTHER.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from solvers._common import (
    LRUCache,
    clock,
    dense_csc,
    finish,
    quiet_stdout,
    upper_csc,
    upper_pattern,
)
from solvers.base import QP, Settings, Solution, SolverBase, Status

_STATUS = {
    "OSQP_SOLVED": Status.SOLVED,
    "OSQP_SOLVED_INACCURATE": Status.SOLVED_INACCURATE,
    "OSQP_PRIMAL_INFEASIBLE": Status.PRIMAL_INFEASIBLE,
    "OSQP_PRIMAL_INFEASIBLE_INACCURATE": Status.PRIMAL_INFEASIBLE,
    "OSQP_DUAL_INFEASIBLE": Status.DUAL_INFEASIBLE,
    "OSQP_DUAL_INFEASIBLE_INACCURATE": Status.DUAL_INFEASIBLE,
    "OSQP_MAX_ITER_REACHED": Status.MAX_ITER,
    "OSQP_TIME_LIMIT_REACHED": Status.TIME_LIMIT,
    "OSQP_NON_CVX": Status.INVALID_PROBLEM,
}


CHECK_TERMINATION = 10
"""Iterations between termination checks (OSQP's default 25): on the controller QPs the
median drops from 100 to 80-90 iterations at 1e-3; a check costs about one iteration."""

RHO = 0.1
"""OSQP's initial ADMM step size (its default), set again before every solve of a cached
solver: adaptive rho leaves the last problem's value behind, and a problem solved after one
whose rho drifted far could stall (SOLVED_INACCURATE at max_iter where a fresh solver takes
40 iterations), so a robot's answer depended on which QP came before it."""

POLISH_RETRIES = 2
"""When a requested polish fails (OSQP guessed the active set wrong, e.g. one of four rows
at a vertex missed at 1e-3), ADMM continues from its iterate with ``eps / 10`` and polishes
again, up to this many times; then the unpolished solution is returned."""


def osqp_options(s: Settings) -> dict[str, Any]:
    """Translate ``Settings`` to OSQP 1.x setup keywords."""
    return {
        "eps_abs": s.eps_abs,
        "eps_rel": s.eps_rel,
        "max_iter": int(s.max_iter),
        "time_limit": 1e10 if s.time_limit_s is None else float(s.time_limit_s),
        "warm_starting": bool(s.warm_start),
        "polishing": bool(s.polish),
        "verbose": bool(s.verbose),
        "check_termination": CHECK_TERMINATION,
        "rho": RHO,
    }


class _Result(NamedTuple):
    """What a solve returns, read from OSQP's info/solution."""

    x: np.ndarray
    y: np.ndarray
    status_val: int
    status: str
    iterations: int
    status_polish: int


_INFTY = 1e30  # OSQP_INFTY: the wrapper clips l/u to +-1e30


def _solve_public(solver: Any) -> _Result:
    res = solver.solve(raise_error=False)
    i = res.info
    return _Result(res.x, res.y, i.status_val, i.status, int(i.iter), i.status_polish)


def _update_solve_core(core: Any, q: np.ndarray, lo: np.ndarray, up: np.ndarray,
                       Px: np.ndarray, Ax: np.ndarray) -> _Result:
    """``OSQP.update`` + ``OSQP.solve`` on the wrapper's pybind core (same calls, without
    the wrapper's per-call ``constant()`` lookups and info copy: ~70 us less per call)."""
    core.update_data_vec(q=q, l=np.maximum(lo, -_INFTY), u=np.minimum(up, _INFTY))
    if Px.size or Ax.size:
        core.update_data_mat(P_x=Px, P_i=None, A_x=Ax if Ax.size else None, A_i=None)
    core.update_rho(RHO)  # each problem from OSQP's initial rho, not the last one's adapted
    core.solve()
    i, sol = core.info, core.solution
    return _Result(np.array(sol.x), np.array(sol.y), i.status_val, i.status, int(i.iter),
                   i.status_polish)


_POLISH_FAILED = -1  # info.status_polish: 1 done, 0 not performed, -1 unsuccessful

_NONCVX_ERROR = 4  # osqp.ext_builtin.osqp_error_type.OSQP_NONCVX_ERROR in OSQP 1.x


def _exception_status(exc: Exception) -> Status:
    """Status of an exception raised by OSQP setup/update/solve."""
    code = exc.args[0] if exc.args else None
    if code == _NONCVX_ERROR or "convex" in str(exc).lower():
        return Status.INVALID_PROBLEM
    return Status.NUMERICAL_ERROR


class OsqpSolver(SolverBase):
    """OSQP with per-shape caching and the ``update`` path; batches are a loop."""

    name = "osqp"

    def __init__(self, settings: Settings | None = None, cache_size: int = 16) -> None:
        super().__init__(settings)
        import osqp

        self._cache = LRUCache(cache_size)
        self._status_names = {getattr(osqp.SolverStatus, k): k for k in _STATUS}
        self._ok_vals = {getattr(osqp.SolverStatus, k) for k, v in _STATUS.items() if v.ok}
        self._solved_val = osqp.SolverStatus.OSQP_SOLVED
        self._tri: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _data(self, qp: QP) -> tuple[np.ndarray, ...]:
        """``(Px, q, Ax, l, u)``: CSC data of the dense patterns and the bound vectors."""
        n = qp.n
        if n not in self._tri:
            self._tri[n] = upper_pattern(n)[2:]
        rows, cols = self._tri[n]
        if not qp.m:
            return qp.P[rows, cols], qp.q, np.zeros(0), np.zeros(0), np.zeros(0)
        return qp.P[rows, cols], qp.q, qp.A.ravel(order="F"), qp.l, qp.u

    def _native(self, key: tuple, qp: QP) -> tuple[_Result, bool, float, float]:
        """Set up or update the cached solver ``key`` with ``qp`` and solve; returns
        ``(result, cache_hit, build_s, solve_s)``."""
        import osqp

        t0 = clock()
        Px, q, Ax, lo, up = self._data(qp)
        solver = self._cache.get(key)
        hit, build = solver is not None, 0.0
        try:
            with quiet_stdout(not self.settings.verbose):
                if solver is None:
                    P = upper_csc(qp.P)
                    A = dense_csc(qp.A if qp.m else np.zeros((0, qp.n)))
                    solver = osqp.OSQP()
                    solver.setup(P, q, A, lo, up, **osqp_options(self.settings))
                    self._cache.put(key, solver)
                    build = clock() - t0
                    t0 = clock()
                    res = _solve_public(solver)
                elif hasattr(getattr(solver, "_solver", None), "update_data_vec"):
                    # OSQP 1.x: the wrapper's pybind core
                    res = _update_solve_core(solver._solver, q, lo, up, Px, Ax)
                else:
                    solver.update(q=q, l=lo, u=up, Px=Px, Ax=Ax)
                    res = _solve_public(solver)
            if self.settings.polish and res.status_polish == _POLISH_FAILED and \
                    res.status_val in self._ok_vals:
                with quiet_stdout(not self.settings.verbose):
                    res = self._repolish(solver, res)
        except Exception:
            self._cache.pop(key, None)
            raise
        return res, hit, build, clock() - t0

    def _repolish(self, solver: Any, res: _Result) -> _Result:
        """Continue ADMM from ``res`` at ``eps / 10`` per retry until a polish succeeds
        (``POLISH_RETRIES``); only a SOLVED retry replaces ``res``; iterations add up (each
        retry has the full ``max_iter``). Settings are restored afterwards."""
        s, iters = self.settings, res.iterations
        try:
            for k in range(1, POLISH_RETRIES + 1):
                solver.update_settings(eps_abs=s.eps_abs * 10.0 ** -k,
                                       eps_rel=s.eps_rel * 10.0 ** -k, warm_starting=True)
                solver.warm_start(x=res.x, y=res.y)
                new = _solve_public(solver)
                iters += new.iterations
                if new.status_val != self._solved_val:  # keep the SOLVED, unpolished answer
                    break
                res = new
                if res.status_polish != _POLISH_FAILED:
                    break
        finally:
            solver.update_settings(eps_abs=s.eps_abs, eps_rel=s.eps_rel,
                                   warm_starting=bool(s.warm_start))
        return res._replace(iterations=iters)

    def _status(self, key: tuple, res: _Result) -> Status:
        status = _STATUS.get(self._status_names.get(res.status_val, ""), Status.OTHER)
        solver = self._cache.get(key)
        if status in (Status.INVALID_PROBLEM, Status.NUMERICAL_ERROR, Status.OTHER):
            self._cache.pop(key, None)  # the native solver may be left unusable
        elif not status.ok and self.settings.warm_start and solver is not None:
            solver.warm_start(x=np.zeros(len(res.x)), y=np.zeros(len(res.y)))
        return status

    def solve(self, qp: QP) -> Solution:
        if qp.cones:
            return self.unsupported(
                "osqp has no cones; replace each SOC by polygon rows "
                "(solvers.polygon.replace_cones)"
            )
        key = (qp.n, qp.m)
        t0 = clock()
        try:
            res, hit, build, solve = self._native(key, qp)
        except Exception as exc:  # noqa: BLE001  any native failure becomes a status
            return finish(qp, self.name, _exception_status(exc), None, None, iterations=None,
                          build_time_s=0.0, solve_time_s=clock() - t0,
                          info={"native_status": f"exception {exc!r}", "message": str(exc)})
        status = self._status(key, res)
        info = {"native_status": res.status, "cache_hit": hit,
                "status_polish": res.status_polish}
        return finish(qp, self.name, status, res.x, res.y, iterations=res.iterations,
                      build_time_s=build, solve_time_s=solve, info=info)

    # solve_batch: SolverBase's loop. A block-diagonal batch (one OSQP for all robots) was
    # slower and less accurate on the VPFM-QP problems (profile, 19 robots per step, realtime:
    # 115 joint iterations against 60 alone, ~150 against ~125 us per robot; before the polish
    # retries the default profile was off by 1.7e-2): the slowest robot sets the iteration
    # count, and one wrong active-set guess fails the polish of all of them.
