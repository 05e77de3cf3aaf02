"""A stack of same-size QPs as arrays, for back-ends that solve many small problems at once.

``Stack(P (N, n, n), q (N, n), A (N, m, n) | None, l, u (N, m), cones)`` holds N problems of
``n`` variables and ``m`` rows each (``cones[i]``: problem i's SOCs). ``stack.qps()`` are the
same problems as ``QP`` objects (views, unchecked: the caller guarantees them valid, as for
``QP.trusted``). ``Solver.solve_stack(stack)`` returns what ``solve_batch(stack.qps())``
returns; a back-end may do it without the per-problem objects (``clarabel``: the same native
calls on the same data, so x, y, status and iterations are bit for bit those of
``solve_batch``; the objective is computed for the whole stack at once, equal to rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solvers.base import QP, SOC


@dataclass
class Stack:
    """N QPs of one size: ``min 0.5 x'P_i x + q_i'x  s.t.  l_i <= A_i x <= u_i, cones[i]``."""

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray | None = None
    l: np.ndarray | None = None
    u: np.ndarray | None = None
    cones: list[tuple[SOC, ...]] | None = None

    def __len__(self) -> int:
        return self.P.shape[0]

    @property
    def n(self) -> int:
        return self.P.shape[-1]

    @property
    def m(self) -> int:
        return 0 if self.A is None else self.A.shape[1]

    def cone(self, i: int) -> tuple[SOC, ...]:
        return () if self.cones is None else self.cones[i]

    def qp(self, i: int) -> QP:
        if self.A is None or self.m == 0:
            return QP.trusted(self.P[i], self.q[i], cones=self.cone(i))
        return QP.trusted(self.P[i], self.q[i], self.A[i], self.l[i], self.u[i], self.cone(i))

    def qps(self) -> list[QP]:
        return [self.qp(i) for i in range(len(self))]


def objectives(P: np.ndarray, q: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``0.5 x_i'P_i x_i + q_i'x_i`` of stacked problems (k, n, n), (k, n), (k, n)."""
    return 0.5 * np.einsum("ki,kij,kj->k", x, P, x) + np.einsum("ki,ki->k", q, x)
