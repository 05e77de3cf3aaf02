"""A stack of same-size QPs as arrays, for back-ends that solve many small problems at once.

``Stack(P (N, n, n), q (N, n), A (N, m, n) | None, l, u (N, m), cones)`` holds N problems of
``n`` variables and ``m`` rows each (``cones[i]``: problem i's SOCs, from a list of tuples or
a ``SharedCones``: the same cone rows for every problem, each with its own bounds).
``stack.qps()`` are the same problems as ``QP`` objects (views, unchecked: the caller
guarantees them valid, as for ``QP.trusted``). ``Solver.solve_stack(stack)`` returns what
``solve_batch(stack.qps())`` returns; a back-end may do it without the per-problem objects
(``clarabel``: the same native calls on the same data, so x, y, status and iterations are bit
for bit those of ``solve_batch``; the objective is computed for the whole stack at once, equal
to rounding). ``Solver.solve_stack_result(stack)`` is the part of those solutions a
controller reads (x, status, iterations, times) as a ``StackResult`` of arrays and lists.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solvers.base import QP, SOC, Solution, SolverInputError


@dataclass(frozen=True)
class SharedCones:
    """The cones of a stack whose problems share the cone rows: problem i has
    ``SOC(rows[j], float(bounds[i, j]))`` for every j (``bounds`` (N, len(rows)))."""

    rows: tuple[tuple[int, ...], ...]
    bounds: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "rows", tuple(tuple(int(j) for j in r) for r in self.rows))
        shape = np.shape(self.bounds)
        if len(shape) != 2 or shape[1] != len(self.rows):
            raise SolverInputError(f"SharedCones: bounds must be (N, {len(self.rows)}) for "
                                   f"{len(self.rows)} cone(s), got shape {shape}")

    def __len__(self) -> int:
        return self.bounds.shape[0]

    def __getitem__(self, i: int) -> tuple[SOC, ...]:
        return tuple(SOC(r, float(b)) for r, b in zip(self.rows, self.bounds[i]))


@dataclass
class Stack:
    """N QPs of one size: ``min 0.5 x'P_i x + q_i'x  s.t.  l_i <= A_i x <= u_i, cones[i]``."""

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray | None = None
    l: np.ndarray | None = None
    u: np.ndarray | None = None
    cones: list[tuple[SOC, ...]] | SharedCones | None = None

    def __post_init__(self) -> None:
        if self.cones is not None and len(self.cones) != len(self):
            raise SolverInputError(f"Stack: {len(self.cones)} cone entries for {len(self)} "
                                   "problems")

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

    def result(self, solutions: list[Solution]) -> StackResult:
        """The solutions of this stack's problems as one ``StackResult``."""
        return StackResult.of(solutions, self.n)


@dataclass
class StackResult:
    """Of the solutions of a stack's problems: x (N, n) (NaN rows where not ``ok``), ok (N,),
    and per problem the status name, iterations, build and solve time (``Solution``'s)."""

    x: np.ndarray
    ok: np.ndarray
    status: list[str]
    iterations: list[int | None]
    build_time_s: list[float]
    solve_time_s: list[float]

    @classmethod
    def empty(cls, N: int, n: int) -> StackResult:
        return cls(np.full((N, n), np.nan), np.zeros(N, bool), [""] * N, [None] * N,
                   [0.0] * N, [0.0] * N)

    def put(self, i: int, sol: Solution) -> None:
        """Problem i's entries from its ``Solution``."""
        self.ok[i] = sol.status.ok
        if sol.status.ok:
            self.x[i] = sol.x
        self.status[i], self.iterations[i] = sol.status.name, sol.iterations
        self.build_time_s[i], self.solve_time_s[i] = sol.build_time_s, sol.solve_time_s

    @classmethod
    def of(cls, solutions: list[Solution], n: int) -> StackResult:
        out = cls.empty(len(solutions), n)
        for i, sol in enumerate(solutions):
            out.put(i, sol)
        return out


def objectives(P: np.ndarray, q: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``0.5 x_i'P_i x_i + q_i'x_i`` of stacked problems (k, n, n), (k, n), (k, n)."""
    return 0.5 * np.einsum("ki,kij,kj->k", x, P, x) + np.einsum("ki,ki->k", q, x)
