"""cvxpy back-ends ("cvxpy-clarabel", "cvxpy-osqp"): the prototyping path (~ms per solve).

One DPP-parametrized problem per structure (n, m, which sides are finite or equal, cone
rows), built once and cached per instance:

    minimize 0.5 ||L x||^2 + q'x   s.t.  G_eq x == b_eq,  G_u x <= u,  G_l x >= l,
                                         ||x[rows]|| <= bound

with Parameters ``L`` (``P = L'L`` from an eigen-decomposition of P), ``q``, the row blocks,
their bounds and the cone bounds, so later solves only re-apply parameters. The build
includes cvxpy's DPP compilation (``get_problem_data``); a cache hit reports
``build_time_s == 0.0``. Cones work with clarabel; with osqp they are UNSUPPORTED.
An indefinite P is INVALID_PROBLEM (detected from the eigenvalues before solving).

Status mapping (cvxpy status strings): optimal -> SOLVED; optimal_inaccurate ->
SOLVED_INACCURATE; infeasible(_inaccurate) -> PRIMAL_INFEASIBLE; unbounded(_inaccurate)
-> DUAL_INFEASIBLE; user_limit -> MAX_ITER (cvxpy merges iteration and time limits);
infeasible_or_unbounded -> OTHER; ``cvxpy.error.SolverError`` -> NUMERICAL_ERROR.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from solvers._common import LRUCache, clock, finish, quiet_stdout
from solvers.base import QP, Settings, Solution, SolverBase, Status

_STATUS = {
    "optimal": Status.SOLVED,
    "optimal_inaccurate": Status.SOLVED_INACCURATE,
    "infeasible": Status.PRIMAL_INFEASIBLE,
    "infeasible_inaccurate": Status.PRIMAL_INFEASIBLE,
    "unbounded": Status.DUAL_INFEASIBLE,
    "unbounded_inaccurate": Status.DUAL_INFEASIBLE,
    "user_limit": Status.MAX_ITER,
    "infeasible_or_unbounded": Status.OTHER,
}


def solver_options(solver: str, s: Settings) -> dict[str, Any]:
    """``Settings`` as cvxpy ``solve(**opts)`` keywords for ``solver`` ("CLARABEL"/"OSQP")."""
    if solver == "OSQP":
        opts: dict[str, Any] = {"eps_abs": s.eps_abs, "eps_rel": s.eps_rel,
                                "max_iter": int(s.max_iter), "polishing": bool(s.polish)}
        if s.time_limit_s is not None:
            opts["time_limit"] = float(s.time_limit_s)
        return opts
    cap = 1e-8  # as the clarabel back-end: an IPM gains little from looser tolerances
    opts = {"tol_gap_abs": min(s.eps_abs, cap), "tol_gap_rel": min(s.eps_rel, cap),
            "tol_feas": min(s.eps_abs, s.eps_rel, cap), "max_iter": int(s.max_iter),
            "presolve_enable": False}
    if s.time_limit_s is not None:
        opts["time_limit"] = float(s.time_limit_s)
    return opts


class _Model:
    """A cached parametrized cvxpy problem of one structure."""

    def __init__(self, qp: QP, eq: np.ndarray, up: np.ndarray, lo: np.ndarray) -> None:
        import cvxpy as cp

        n = qp.n
        self.x = cp.Variable(n)
        self.L = cp.Parameter((n, n))
        self.q = cp.Parameter(n)
        self.eq, self.up, self.lo = eq, up, lo
        self.blocks: list[tuple[Any, Any, np.ndarray, str]] = []
        cons = []
        for idx, side in ((eq, "eq"), (up, "up"), (lo, "lo")):
            if idx.size:
                G, b = cp.Parameter((idx.size, n)), cp.Parameter(idx.size)
                Gx = G @ self.x
                cons.append(Gx == b if side == "eq" else Gx <= b if side == "up" else Gx >= b)
                self.blocks.append((G, b, idx, side))
        self.row_cons = list(cons)
        self.bounds = []
        for c in qp.cones:
            bnd = cp.Parameter(nonneg=True)
            cons.append(cp.norm(self.x[list(c.rows)], 2) <= bnd)
            self.bounds.append(bnd)
        obj = 0.5 * cp.sum_squares(self.L @ self.x) + self.q @ self.x
        self.problem = cp.Problem(cp.Minimize(obj), cons)
        assert self.problem.is_dcp(dpp=True)

    def load(self, qp: QP, L: np.ndarray) -> None:
        self.L.value, self.q.value = L, qp.q
        for G, b, idx, side in self.blocks:
            G.value = qp.A[idx]
            b.value = qp.u[idx] if side == "up" else qp.l[idx]
        for bnd, c in zip(self.bounds, qp.cones):
            bnd.value = c.bound

    def row_duals(self, m: int) -> np.ndarray:
        """Row duals in the OSQP sign convention (``+`` at an active upper bound)."""
        y = np.zeros(m)
        for (_, _, idx, side), con in zip(self.blocks, self.row_cons):
            d = np.asarray(con.dual_value, dtype=float).reshape(-1)
            y[idx] += -d if side == "lo" else d
        return y


class CvxpySolver(SolverBase):
    """A DPP cvxpy model per structure, solved with ``solver`` ("CLARABEL" or "OSQP")."""

    def __init__(self, settings: Settings | None = None, solver: str = "CLARABEL",
                 cache_size: int = 16) -> None:
        super().__init__(settings)
        import cvxpy  # noqa: F401  (fail early if missing)

        self.solver = solver.upper()
        if self.solver not in ("CLARABEL", "OSQP"):
            raise ValueError(f"cvxpy back-end supports CLARABEL and OSQP, got {solver!r}")
        self.name = f"cvxpy-{self.solver.lower()}"
        self._opts = solver_options(self.solver, self.settings)
        self._cache = LRUCache(cache_size)

    def solve(self, qp: QP) -> Solution:
        if qp.cones and self.solver == "OSQP":
            return self.unsupported("cvxpy-osqp cannot handle cones (osqp is a QP solver)")
        t0 = clock()
        w, V = np.linalg.eigh(qp.P)
        if w.min() < -1e-10 * max(1.0, float(np.abs(w).max())):
            return finish(qp, self.name, Status.INVALID_PROBLEM, None, None, iterations=None,
                          build_time_s=0.0, solve_time_s=clock() - t0,
                          info={"native_status": "indefinite",
                                "message": f"P is not PSD (min eigenvalue {w.min():.3g})"})
        L = np.sqrt(np.maximum(w, 0.0))[:, None] * V.T
        m = qp.m
        lo = qp.l if m else np.zeros(0)
        up = qp.u if m else np.zeros(0)
        eq = np.flatnonzero(lo == up)
        up_i = np.flatnonzero((lo != up) & np.isfinite(up))
        lo_i = np.flatnonzero((lo != up) & np.isfinite(lo))
        key = (qp.n, m, eq.tobytes(), up_i.tobytes(), lo_i.tobytes(),
               tuple(c.rows for c in qp.cones))
        model = self._cache.get(key)
        hit, build = model is not None, 0.0
        if model is None:
            model = _Model(qp, eq, up_i, lo_i)
            model.load(qp, L)
            model.problem.get_problem_data(self.solver)  # DPP compilation, cached by cvxpy
            self._cache.put(key, model)
            build = clock() - t0
            t0 = clock()
        else:
            model.load(qp, L)
        return self._run(qp, model, hit, build, t0)

    def _run(self, qp: QP, model: _Model, hit: bool, build: float, t0: float) -> Solution:
        import cvxpy as cp

        try:
            with quiet_stdout(not self.settings.verbose), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "Solution may be inaccurate": in status
                model.problem.solve(solver=self.solver, warm_start=self.settings.warm_start,
                                    verbose=self.settings.verbose, **self._opts)
        except cp.error.SolverError as exc:
            return finish(qp, self.name, Status.NUMERICAL_ERROR, None, None, iterations=None,
                          build_time_s=build, solve_time_s=clock() - t0,
                          info={"native_status": "SolverError", "message": str(exc),
                                "cache_hit": hit})
        t1 = clock()
        native = str(model.problem.status)
        status = _STATUS.get(native, Status.OTHER)
        stats = model.problem.solver_stats
        iters = None if stats is None or stats.num_iters is None else int(stats.num_iters)
        y = model.row_duals(qp.m) if status.ok else None
        return finish(qp, self.name, status, model.x.value, y, iterations=iters,
                      build_time_s=build, solve_time_s=t1 - t0,
                      info={"native_status": native, "cache_hit": hit})
