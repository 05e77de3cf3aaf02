"""Clarabel back-end ("clarabel") through the direct ``clarabel.DefaultSolver`` API.

Rows become cones of ``A_c x + s = b_c``: ``l == u`` rows a ``ZeroConeT``, every finite
upper side ``a'x <= u`` and finite lower side ``-a'x <= -l`` one ``NonnegativeConeT``
block; rows with both sides infinite are dropped. Each ``SOC`` is a true
``SecondOrderConeT(k + 1)`` on ``(bound, x[rows])``.

One native solver per *structure* (n, m, which sides are finite or equal, cone rows), in a
per-instance LRU cache (batches: one per structure and batch size). Clarabel 0.11 has
``DefaultSolver.update(P=, q=, A=, b=)`` for same-pattern data; it refuses updates while
its presolve is on, so presolve is disabled (the infinite sides it would remove are never
passed). A cache hit reports
``build_time_s == 0.0`` and counts the update in ``solve_time_s``. Interior point:
``settings.warm_start`` and ``settings.polish`` do not apply.

Status mapping: Solved -> SOLVED; AlmostSolved -> SOLVED_INACCURATE;
(Almost)PrimalInfeasible -> PRIMAL_INFEASIBLE; (Almost)DualInfeasible -> DUAL_INFEASIBLE;
MaxIterations -> MAX_ITER; MaxTime -> TIME_LIMIT; NumericalError, InsufficientProgress,
an exception -> NUMERICAL_ERROR; Unsolved, CallbackTerminated -> OTHER.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from solvers._common import (
    LRUCache,
    block_diag_csc,
    clock,
    dense_csc,
    finish,
    native_values,
    split_time,
    upper_csc,
    upper_pattern,
)
from solvers.base import QP, Settings, Solution, SolverBase, Status

_STATUS = {
    "Solved": Status.SOLVED,
    "AlmostSolved": Status.SOLVED_INACCURATE,
    "PrimalInfeasible": Status.PRIMAL_INFEASIBLE,
    "AlmostPrimalInfeasible": Status.PRIMAL_INFEASIBLE,
    "DualInfeasible": Status.DUAL_INFEASIBLE,
    "AlmostDualInfeasible": Status.DUAL_INFEASIBLE,
    "MaxIterations": Status.MAX_ITER,
    "MaxTime": Status.TIME_LIMIT,
    "NumericalError": Status.NUMERICAL_ERROR,
    "InsufficientProgress": Status.NUMERICAL_ERROR,
}


IPM_TOL_CAP = 1e-8
"""Clarabel never runs looser than its own default 1e-8: an interior point method saves
about one of ~7 iterations at 1e-4, while 3.8% of controller QPs were then off by > 1e-3
(1e-6: 4% off by > 1e-5)."""


def clarabel_settings(s: Settings) -> Any:
    """Translate ``Settings`` to ``clarabel.DefaultSettings`` (tolerances capped at
    ``IPM_TOL_CAP``; ``high_accuracy`` 1e-9 passes through)."""
    import clarabel

    cs = clarabel.DefaultSettings()
    cs.tol_gap_abs = min(s.eps_abs, IPM_TOL_CAP)
    cs.tol_gap_rel = min(s.eps_rel, IPM_TOL_CAP)
    cs.tol_feas = min(s.eps_abs, s.eps_rel, IPM_TOL_CAP)
    cs.max_iter = int(s.max_iter)
    cs.time_limit = float("inf") if s.time_limit_s is None else float(s.time_limit_s)
    cs.verbose = bool(s.verbose)
    cs.presolve_enable = False
    cs.iterative_refinement_enable = bool(s.refine)
    cs.chordal_decomposition_enable = False
    return cs


class _Native(NamedTuple):
    """The parts of a ``clarabel.DefaultSolution`` we use, as numpy arrays."""

    status: str
    x: np.ndarray
    z: np.ndarray
    iterations: int


def structure_key(qp: QP) -> tuple:
    """Cheap key of what fixes Clarabel's cones: n, per-row kind codes, cone rows."""
    if qp.m:
        rows = (qp.l == qp.u).tobytes() + np.isfinite(qp.u).tobytes() + \
            np.isfinite(qp.l).tobytes()
    else:
        rows = b""
    return (qp.n, rows, tuple(c.rows for c in qp.cones))


class _Layout:
    """Where each row / cone of a QP goes in Clarabel's ``A_c x + s = b_c``: equality rows,
    then finite upper sides, then (negated) finite lower sides, then one block per cone."""

    def __init__(self, qp: QP) -> None:
        m, n = qp.m, qp.n
        self.key = structure_key(qp)
        lo = qp.l if m else np.zeros(0)
        up = qp.u if m else np.zeros(0)
        neq = lo != up
        self.eq = np.flatnonzero(~neq)
        self.up = np.flatnonzero(neq & np.isfinite(up))
        self.lo = np.flatnonzero(neq & np.isfinite(lo))
        self.sel = np.concatenate([self.eq, self.up, self.lo])
        self.sign = np.concatenate([np.ones(self.eq.size + self.up.size), -np.ones(self.lo.size)])
        # b = u for equality / upper rows, -l for lower rows: indices into [u, l]
        self.b_at = np.where(self.sign > 0, self.sel, self.sel + m)
        self.sign_col = self.sign[:, None]
        self.cone_rows = tuple(c.rows for c in qp.cones)
        self.n_lin = self.sel.size
        self.n_rows = self.n_lin + sum(len(r) + 1 for r in self.cone_rows)
        self.template = np.zeros((self.n_rows, n))  # cone rows are constant: -I on x[rows]
        self.bound_at: list[int] = []
        r = self.n_lin
        for rows in self.cone_rows:
            self.template[np.arange(r + 1, r + 1 + len(rows)), list(rows)] = -1.0
            self.bound_at.append(r)
            r += len(rows) + 1

    def matrices(self, qp: QP) -> tuple[np.ndarray, np.ndarray]:
        """Dense ``A_c`` (Fortran order: its CSC data is ``A_c.ravel("F")``, a view) and
        ``b_c``; fresh arrays."""
        nl = self.n_lin
        Ac = np.empty(self.template.shape, order="F")
        bc = np.zeros(self.n_rows)
        if nl:
            np.multiply(self.sign_col, qp.A[self.sel], out=Ac[:nl])
            np.multiply(self.sign, np.concatenate((qp.u, qp.l))[self.b_at], out=bc[:nl])
        if nl < self.n_rows:
            Ac[nl:] = self.template[nl:]
        for at, c in zip(self.bound_at, qp.cones):
            bc[at] = c.bound
        return Ac, bc

    def cones(self) -> list[Any]:
        import clarabel

        out: list[Any] = []
        if self.eq.size:
            out.append(clarabel.ZeroConeT(int(self.eq.size)))
        if self.up.size + self.lo.size:
            out.append(clarabel.NonnegativeConeT(int(self.up.size + self.lo.size)))
        out += [clarabel.SecondOrderConeT(len(r) + 1) for r in self.cone_rows]
        return out

    def row_duals(self, z: np.ndarray, m: int) -> np.ndarray:
        """Row duals (OSQP sign convention) from Clarabel's ``z``."""
        if not self.n_lin:
            return np.zeros(m)
        return np.bincount(self.sel, weights=self.sign * z[: self.n_lin], minlength=m)


class ClarabelSolver(SolverBase):
    """Clarabel interior point with per-structure caching, ``update`` and batches."""

    name = "clarabel"
    status_map = _STATUS  # Clarabel's status names to ours (`clarabel_stack` reads it here)

    def __init__(self, settings: Settings | None = None, cache_size: int = 16) -> None:
        # 16: VPFM-QP with pruned safety rows has up to 13 structures (0-12 rows)
        super().__init__(settings)
        import clarabel  # noqa: F401  (fail early if missing)

        self._cache = LRUCache(cache_size)
        self._cache_size = cache_size
        self._native_settings = clarabel_settings(self.settings)
        self._tri: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._layouts: OrderedDict[tuple, _Layout] = OrderedDict()

    def _layout(self, qp: QP) -> _Layout:
        """The (cached) layout of ``qp``'s structure."""
        key = structure_key(qp)
        layout = self._layouts.get(key)
        if layout is None:
            layout = self._layouts[key] = _Layout(qp)
            while len(self._layouts) > 4 * self._cache_size:
                self._layouts.popitem(last=False)
        return layout

    def _settings_for(self, k: int) -> Any:
        """Native settings for a block of ``k`` problems: the duality gap tolerances divided
        by ``k``, since the block's gap is the sum of its problems' gaps (with the single
        problem's tolerances one robot could take the whole budget: x off by 9e-4 instead of
        3e-5 on the controller QPs)."""
        if k == 1:
            return self._native_settings
        cs = clarabel_settings(self.settings)
        cs.tol_gap_abs /= k
        cs.tol_gap_rel /= k
        return cs

    def _triangle(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Row/column indices of the dense upper-triangular CSC data of an (n, n) P."""
        if n not in self._tri:
            self._tri[n] = upper_pattern(n)[2:]
        return self._tri[n]

    def _native(self, key: tuple, qps: Sequence[QP], layout: _Layout,
                t0: float) -> tuple[Any, bool, float, float]:
        """Build or update the cached solver ``key`` for ``qps`` (all of ``layout``'s
        structure) stacked block-diagonally, and solve; ``t0`` is when the call started.
        Returns ``(result, hit, build_s, solve_s)``; ``result.x`` / ``.z`` are arrays."""
        mats = [layout.matrices(qp) for qp in qps]
        solver = self._cache.get(key)
        hit, build = solver is not None, 0.0
        try:
            if solver is None:
                import clarabel

                P = block_diag_csc([upper_csc(qp.P) for qp in qps])
                A = block_diag_csc([dense_csc(Ac) for Ac, _ in mats])
                solver = clarabel.DefaultSolver(
                    P, np.concatenate([qp.q for qp in qps]), A,
                    np.concatenate([bc for _, bc in mats]), layout.cones() * len(qps),
                    self._settings_for(len(qps)))
                self._cache.put(key, solver)
                build = clock() - t0
                t0 = clock()
            elif len(qps) == 1:  # no concatenations
                rows, cols = self._triangle(qps[0].n)
                Ac, bc = mats[0]
                kw: dict[str, Any] = {"P": qps[0].P[rows, cols], "q": qps[0].q}
                if layout.n_rows:
                    kw["A"], kw["b"] = Ac.ravel(order="F"), bc
                solver.update(**native_values(kw))
            else:
                rows, cols = self._triangle(qps[0].n)
                kw = {"P": np.concatenate([qp.P[rows, cols] for qp in qps]),
                      "q": np.concatenate([qp.q for qp in qps])}
                if layout.n_rows:
                    kw["A"] = np.concatenate([Ac.ravel(order="F") for Ac, _ in mats])
                    kw["b"] = np.concatenate([bc for _, bc in mats])
                solver.update(**native_values(kw))
            res = solver.solve()
            res = _Native(str(res.status), np.asarray(res.x), np.asarray(res.z),
                          int(res.iterations))
        except Exception:
            self._cache.pop(key, None)
            raise
        return res, hit, build, clock() - t0

    def solve(self, qp: QP) -> Solution:
        t0 = clock()
        layout = self._layout(qp)
        try:
            res, hit, build, solve = self._native(layout.key, [qp], layout, t0)
        except Exception as exc:  # noqa: BLE001  any native failure becomes a status
            return finish(qp, self.name, Status.NUMERICAL_ERROR, None, None, iterations=None,
                          build_time_s=0.0, solve_time_s=clock() - t0,
                          info={"native_status": f"exception {exc!r}", "message": str(exc)})
        native = res.status
        status = _STATUS.get(native, Status.OTHER)
        y = layout.row_duals(res.z, qp.m) if status.ok else None
        return finish(qp, self.name, status, res.x, y, iterations=res.iterations,
                      build_time_s=build, solve_time_s=solve,
                      info={"native_status": native, "cache_hit": hit})

    def solve_batch(self, qps: Sequence[QP]) -> list[Solution]:
        """Problems of one structure are solved as one block-diagonal problem
        (``bench.run_batch``, shared loaded machine: 1.4-1.5x faster than a loop for 10
        controller QPs, 1.1-3.1x for 20). Each solution gets ``1/k`` of
        the batch's build and solve time and ``info["batch_size"] = k``; iterations are
        the joint count. A joint status that is not ok re-solves the group one by one."""
        out: list[Solution | None] = [None] * len(qps)
        groups: dict[tuple, tuple[_Layout, list[int]]] = {}
        for i, qp in enumerate(qps):
            layout = self._layout(qp)
            groups.setdefault(layout.key, (layout, []))[1].append(i)
        for layout, idx in groups.values():
            group = [qps[i] for i in idx]
            sols = self._solve_block(layout, group) if len(idx) > 1 else None
            for i, sol in zip(idx, sols or [self.solve(qp) for qp in group]):
                out[i] = sol
        return [s for s in out if s is not None]

    def solve_stack(self, stack: Any) -> list[Solution]:
        """``solve_batch(stack.qps())``, bit for bit, without the per-problem work where a
        structure's block solver is cached (``solvers.clarabel_stack``)."""
        from solvers.clarabel_stack import solve_stack

        return solve_stack(self, stack)

    def solve_stack_result(self, stack: Any) -> Any:
        """``solve_stack``'s solutions as a ``StackResult``, from the same native calls."""
        from solvers.clarabel_stack import solve_stack_result

        return solve_stack_result(self, stack)

    def _solve_block(self, layout: _Layout, qps: list[QP]) -> list[Solution] | None:
        k = len(qps)
        try:
            res, hit, build, solve = self._native(("block", k) + layout.key, qps, layout,
                                                  clock())
        except Exception:  # noqa: BLE001  the caller falls back to one-by-one solves
            return None
        native = res.status
        status = _STATUS.get(native, Status.OTHER)
        if not status.ok:
            return None
        n, r = qps[0].n, layout.n_rows
        xs = res.x.reshape(k, n)
        zs = res.z.reshape(k, r)
        return [
            finish(qp, self.name, status, xs[i], layout.row_duals(zs[i], qp.m),
                   iterations=int(res.iterations), build_time_s=split_time(build, k),
                   solve_time_s=split_time(solve, k),
                   info={"native_status": native, "cache_hit": hit, "batch_size": k})
            for i, qp in enumerate(qps)
        ]
