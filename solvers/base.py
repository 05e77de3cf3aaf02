"""Problem, solution, status and settings types shared by every back-end.

Convention: a QP is

    minimize    0.5 x^T P x + q^T x
    subject to  l <= A x <= u            (rows; -inf / +inf allowed)
                ||x[c.rows]|| <= c.bound  for every c in cones

so the weighted least-squares problem ||W (M x - b)||^2 is ``P = 2 M^T W^2 M``,
``q = -2 M^T W^2 b`` (the constant ``b^T W^2 b`` is dropped from the objective).

Duals ``y`` of the rows follow OSQP's sign convention: ``P x + q + A^T y = 0`` (cones
aside), ``y_i > 0`` where the upper bound is active and ``y_i < 0`` where the lower one is.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np


class SolverInputError(ValueError):
    """A QP (or a helper's argument) is malformed: wrong shape, NaN, l > u, ..."""


@dataclass(frozen=True)
class SOC:
    """Second-order cone constraint ``||x[rows]|| <= bound``."""

    rows: tuple[int, ...]
    bound: float


def _fail(msg: str) -> None:
    raise SolverInputError(msg)


def _vector(name: str, v: Any, size: int) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.shape != (size,):
        _fail(f"{name} must have shape ({size},), got {arr.shape}")
    return arr


@dataclass
class QP:
    """Dense convex QP ``min 0.5 x'Px + q'x  s.t.  l <= A x <= u, cones``; validated on creation.

    ``A`` is ``None`` for a problem without rows (then ``l`` and ``u`` must be ``None`` too);
    with ``A`` given, a missing ``l`` means ``-inf`` and a missing ``u`` means ``+inf``.
    Checks: shapes, finite P/q/A, P symmetric (PSD is not checked: it costs an
    eigen-decomposition; back-ends report a non-convex P as ``INVALID_PROBLEM`` or a non-ok
    status), no NaN in l/u, ``l <= u``, ``l < +inf``, ``u > -inf``, valid cone rows.
    """

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray | None = None
    l: np.ndarray | None = None
    u: np.ndarray | None = None
    cones: tuple[SOC, ...] = ()

    def __post_init__(self) -> None:
        P = np.asarray(self.P, dtype=float)
        if P.ndim != 2 or P.shape[0] != P.shape[1] or P.shape[0] == 0:
            _fail(f"P must be a non-empty square (n, n) matrix, got shape {P.shape}")
        n = P.shape[0]
        q = _vector("q", self.q, n)
        if not (np.isfinite(P).all() and np.isfinite(q).all()):
            _fail("P and q must be finite (found NaN or inf)")
        scale = max(1.0, float(np.abs(P).max()))
        if float(np.abs(P - P.T).max()) > 1e-9 * scale:
            _fail("P must be symmetric")
        self.P, self.q = P, q
        self._check_rows(n)
        self._check_cones(n)

    @classmethod
    def trusted(cls, P: np.ndarray, q: np.ndarray, A: np.ndarray | None = None,
                l: np.ndarray | None = None, u: np.ndarray | None = None,
                cones: tuple[SOC, ...] = ()) -> QP:
        """A QP from float arrays the caller guarantees valid (as `QP` would check), without
        the checks: for hot loops that build many problems of a known form."""
        qp = object.__new__(cls)
        qp.P, qp.q, qp.A, qp.l, qp.u, qp.cones = P, q, A, l, u, cones
        return qp

    def _check_rows(self, n: int) -> None:
        if self.A is None:
            if self.l is not None or self.u is not None:
                _fail("l/u given without A")
            return
        A = np.asarray(self.A, dtype=float)
        if A.ndim != 2 or A.shape[1] != n:
            _fail(f"A must have shape (m, {n}), got {A.shape}")
        if not np.isfinite(A).all():
            _fail("A must be finite (found NaN or inf)")
        m = A.shape[0]
        lo = np.full(m, -np.inf) if self.l is None else _vector("l", self.l, m)
        up = np.full(m, np.inf) if self.u is None else _vector("u", self.u, m)
        if np.isnan(lo).any() or np.isnan(up).any():
            _fail("l and u must not contain NaN (use -inf / +inf for a missing side)")
        bad = np.flatnonzero(lo > up)
        if bad.size:
            i = int(bad[0])
            _fail(f"l <= u violated at row {i}: l={lo[i]!r} > u={up[i]!r}")
        if (lo == np.inf).any() or (up == -np.inf).any():
            _fail("l must be < +inf and u must be > -inf")
        self.A, self.l, self.u = A, lo, up

    def _check_cones(self, n: int) -> None:
        cones = tuple(self.cones)
        for c in cones:
            if not isinstance(c, SOC):
                _fail(f"cones must hold SOC objects, got {type(c).__name__}")
            rows = tuple(int(r) for r in c.rows)
            if not rows or len(set(rows)) != len(rows) or min(rows) < 0 or max(rows) >= n:
                _fail(f"SOC rows must be distinct indices in [0, {n}), got {c.rows}")
            if not (np.isfinite(c.bound) and c.bound >= 0):
                _fail(f"SOC bound must be finite and >= 0, got {c.bound}")
        self.cones = cones

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.P.shape[0]

    @property
    def m(self) -> int:
        """Number of linear rows."""
        return 0 if self.A is None else self.A.shape[0]


class Status(enum.Enum):
    """Back-end independent outcome of a solve."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    NUMERICAL_ERROR = "numerical_error"
    INVALID_PROBLEM = "invalid_problem"
    UNSUPPORTED = "unsupported"
    OTHER = "other"

    @property
    def ok(self) -> bool:
        """True when ``x`` is a (possibly inaccurate) solution."""
        return self in (Status.SOLVED, Status.SOLVED_INACCURATE)


@dataclass
class Solution:
    """Result of one solve.

    ``x`` is set only when ``status.ok`` (a back-end may keep its last iterate in
    ``info["iterate"]``). ``objective`` is ``0.5 x'Px + q'x`` computed from ``x``.
    ``build_time_s`` is the set-up time of a new native solver; it is 0.0 when a cached
    solver was reused, and the data update of that reuse is counted in ``solve_time_s``.
    ``info`` always has ``native_status`` (str), and often ``message`` and ``cache_hit``.
    """

    x: np.ndarray | None
    status: Status
    y: np.ndarray | None = None
    objective: float | None = None
    iterations: int | None = None
    build_time_s: float = 0.0
    solve_time_s: float = 0.0
    backend: str = ""
    info: dict[str, Any] = field(default_factory=dict)


_PROFILES: dict[str, dict[str, Any]] = {
    "default": {},
    "realtime": {"eps_abs": 1e-3, "eps_rel": 1e-3, "max_iter": 1000, "warm_start": False},
    "high_accuracy": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000, "polish": True},
    "lean": {"refine": False},
}


@dataclass(frozen=True)
class Settings:
    """Back-end independent options; each back-end translates them to its own.

    ``time_limit_s=None`` means no limit. ``warm_start`` only matters for back-ends that
    can (osqp, casadi plugins, cvxpy); ``polish`` only for ADMM back-ends (osqp); ``refine``
    (iterative refinement of every KKT solve) only for clarabel.
    """

    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iter: int = 4000
    time_limit_s: float | None = None
    warm_start: bool = True
    polish: bool = True
    refine: bool = True
    verbose: bool = False

    def __post_init__(self) -> None:
        if not (self.eps_abs > 0 and self.eps_rel > 0):
            raise ValueError(f"eps_abs and eps_rel must be > 0, got {self.eps_abs}, "
                             f"{self.eps_rel}")
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter}")
        if self.time_limit_s is not None and not self.time_limit_s > 0:
            raise ValueError(f"time_limit_s must be > 0 or None, got {self.time_limit_s}")

    @staticmethod
    def profile(name: str) -> Settings:
        """Named profile: ``default`` (1e-6, polish), ``realtime`` (1e-3, 1000 iterations,
        polish, no warm start), ``high_accuracy`` (1e-9, 20000 iterations, polish), ``lean``
        (``default`` without clarabel's iterative refinement: its KKT solves cost about a
        third less; on VPFM-QP's problems the same iteration counts, x within about 5e-5).

        ``realtime`` relies on the polish for accuracy: on the VPFM-QP problems OSQP at 1e-3
        with polish is both faster and more accurate (99th percentile 1e-7) than at 1e-4
        without (1e-3); warm starts from another robot's QP cost iterations there."""
        try:
            return replace(Settings(), **_PROFILES[name])
        except KeyError:
            raise ValueError(
                f"unknown settings profile {name!r}; known: {', '.join(_PROFILES)}"
            ) from None


@runtime_checkable
class Solver(Protocol):
    """What ``make_solver`` returns."""

    name: str
    settings: Settings

    def solve(self, qp: QP) -> Solution:
        """Solve one QP."""
        ...

    def solve_batch(self, qps: Sequence[QP]) -> list[Solution]:
        """Solve independent QPs; same results as ``[solve(q) for q in qps]``."""
        ...

    def solve_stack(self, stack: Any) -> list[Solution]:
        """``solve_batch(stack.qps())`` for a ``solvers.stack.Stack``."""
        ...

    def solve_stack_result(self, stack: Any) -> Any:
        """``solve_stack``'s solutions as a ``solvers.stack.StackResult``."""
        ...


class SolverBase:
    """Shared plumbing: settings, a name, a looping ``solve_batch``, an UNSUPPORTED result."""

    name: str = ""

    def __init__(self, settings: Settings | None = None) -> None:
        self.settings = settings if settings is not None else Settings()

    def solve(self, qp: QP) -> Solution:  # pragma: no cover - abstract
        raise NotImplementedError

    def solve_batch(self, qps: Sequence[QP]) -> list[Solution]:
        """Default batch: one ``solve`` per problem."""
        return [self.solve(qp) for qp in qps]

    def solve_stack(self, stack: Any) -> list[Solution]:
        """Default: ``solve_batch`` of the stack's problems (``solvers.stack``)."""
        return self.solve_batch(stack.qps())

    def solve_stack_result(self, stack: Any) -> Any:
        """Default: ``solve_stack``'s solutions as a ``solvers.stack.StackResult``."""
        return stack.result(self.solve_stack(stack))

    def unsupported(self, reason: str) -> Solution:
        """A ``Status.UNSUPPORTED`` solution explaining why in ``info["message"]``."""
        return Solution(
            x=None,
            status=Status.UNSUPPORTED,
            backend=self.name,
            info={"native_status": "unsupported", "message": reason},
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, settings={self.settings!r})"
