"""Closed form of the unconstrained QP: ``P x = -q`` ("lstsq").

- P positive definite (Cholesky succeeds): ``x = -P^{-1} q``, SOLVED.
- P singular PSD and ``q`` in range(P): the minimum-norm minimizer (``np.linalg.lstsq``),
  SOLVED with ``info["message"]`` saying the minimizer is not unique.
- P singular PSD and ``q`` not in range(P): the objective is unbounded below,
  DUAL_INFEASIBLE.
- P indefinite: INVALID_PROBLEM (not convex).
- Rows or cones: UNSUPPORTED (returned, not raised), the reason in ``info["message"]``.
``build_time_s`` is always 0.0 (nothing to set up); ``iterations`` is None.
"""

from __future__ import annotations

import numpy as np

from solvers._common import clock, finish
from solvers.base import QP, Solution, SolverBase, Status


class LstsqSolver(SolverBase):
    """Direct solve of ``P x = -q`` for QPs without rows and cones."""

    name = "lstsq"

    def solve(self, qp: QP) -> Solution:
        if qp.m or qp.cones:
            return self.unsupported(
                "lstsq solves only unconstrained QPs; this one has "
                f"{qp.m} rows and {len(qp.cones)} cones"
            )
        t0 = clock()
        status, x, info = self._solve(qp.P, qp.q)
        t1 = clock()
        return finish(qp, self.name, status, x, None, iterations=None, build_time_s=0.0,
                      solve_time_s=t1 - t0, info=info)

    @staticmethod
    def _solve(P: np.ndarray, q: np.ndarray) -> tuple[Status, np.ndarray | None, dict]:
        try:
            np.linalg.cholesky(P)
            return Status.SOLVED, np.linalg.solve(P, -q), {"native_status": "cholesky"}
        except np.linalg.LinAlgError:
            pass
        w = np.linalg.eigvalsh(P)
        scale = max(1.0, float(np.abs(w).max()))
        if w.min() < -1e-10 * scale:
            return Status.INVALID_PROBLEM, None, {
                "native_status": "indefinite",
                "message": f"P is not positive semidefinite (min eigenvalue {w.min():.3g})",
            }
        x = np.linalg.lstsq(P, -q, rcond=None)[0]
        res = float(np.abs(P @ x + q).max())
        if res <= 1e-9 * max(1.0, float(np.abs(q).max())):
            return Status.SOLVED, x, {
                "native_status": "lstsq",
                "message": "P is singular: minimum-norm minimizer (not unique)",
            }
        return Status.DUAL_INFEASIBLE, None, {
            "native_status": "unbounded",
            "message": "P is singular and q is not in its range: unbounded below",
        }
