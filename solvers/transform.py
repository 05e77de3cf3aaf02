"""Change of variables ``x = T x'`` of a QP: the same problem, better conditioned.

With an invertible ``T``, the QP ``min 0.5 x'Px + q'x, l <= Ax <= u`` becomes

    min 0.5 x''(T'PT)x' + (T'q)'x'   s.t.  l <= (AT) x' <= u

Rows and their bounds are unchanged, so the row duals ``y`` are too
(``T'PT x' + T'q + (AT)'y = T'(Px + q + A'y)``), and so are the objective and the status
(feasibility and boundedness do not depend on ``T``). A cone ``||x[rows]|| <= b`` stays a
cone only when ``T`` maps ``x'[rows]`` to ``c x'[rows]`` alone; it becomes ``||x'[rows]|| <= b/c``.

Two maps (ADMM, OSQP, is what they help; an interior point barely notices):

- ``diagonal(d)``: ``T = diag(d)``. One huge linear cost, such as an exact penalty
  ``rho s``, sets OSQP's cost scaling ``1 / max|q|`` and shrinks every other term;
  ``d = 1/rho`` on that variable (solving for ``rho s``) removes it.
- ``whitening(P, block, threshold)``: ``T = L^-T`` on ``block`` (``P[block, block] = LL'``)
  where that block's condition number exceeds ``threshold``, so its Hessian becomes I.
  Always whitening cost OSQP ~10% more iterations on the controller QPs (median cond 8);
  above 100 it turns 700-1000 iterations into ~300.

Everything broadcasts over leading axes, for stacks of problems of one shape.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from solvers.base import QP, SOC, Solution, SolverInputError


def diagonal(d: np.ndarray) -> np.ndarray:
    """``T = diag(d)`` (stacked for ``d`` of shape ``(..., n)``)."""
    d = np.asarray(d, dtype=float)
    return d[..., :, None] * np.eye(d.shape[-1])


def whitening(P: np.ndarray, block: Sequence[int], threshold: float = 100.0) -> np.ndarray:
    """``T`` whitening ``P[block, block]`` of each problem whose block has a condition number
    above ``threshold`` (estimated from the Cholesky factor as ``(max L_ii / min L_ii)^2``,
    a lower bound), the identity elsewhere, and for a problem whose block is not positive
    definite (any invertible ``T`` gives the same solution)."""
    P = np.asarray(P, dtype=float)
    idx = np.asarray(block)
    T = np.broadcast_to(np.eye(P.shape[-1]), P.shape).copy()
    sub = P[..., idx[:, None], idx[None, :]]
    try:
        L = np.linalg.cholesky(sub)
    except np.linalg.LinAlgError:  # some block is not PD: factor each, identity for those
        if sub.ndim == 2:
            return T
        k = len(idx)
        L = np.stack([_cholesky_or_nan(b) for b in sub.reshape(-1, k, k)]).reshape(sub.shape)
    diag = np.diagonal(L, axis1=-2, axis2=-1)
    with np.errstate(invalid="ignore"):
        bad = (diag.max(-1) / diag.min(-1)) ** 2 > threshold  # NaN (not PD): False
    if bad.any():
        W = np.swapaxes(np.linalg.inv(L[bad] if L.ndim > 2 else L), -1, -2)  # L^-T
        if T.ndim > 2:
            T[np.ix_(np.flatnonzero(bad), idx, idx)] = W
        else:
            T[np.ix_(idx, idx)] = W
    return T


def _cholesky_or_nan(b: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.cholesky(b)
    except np.linalg.LinAlgError:
        return np.full_like(b, np.nan)


def transform_arrays(T: np.ndarray, P: np.ndarray, q: np.ndarray, A: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(T'PT, T'q, AT)`` for ``T, P (..., n, n)``, ``q (..., n)``, ``A (..., m, n)``."""
    Tt = np.swapaxes(T, -1, -2)
    q2 = (Tt @ q[..., None])[..., 0]
    return Tt @ P @ T, q2, None if A is None else A @ T


def _cone(c: SOC, T: np.ndarray) -> SOC:
    r = list(c.rows)
    block = T[np.ix_(r, r)]
    scale = float(block[0, 0])
    other = np.delete(T[r], r, axis=1)
    if scale <= 0 or np.abs(block - scale * np.eye(len(r))).max() > 1e-12 * scale \
            or (other.size and np.abs(other).max() > 0):
        raise SolverInputError(f"T must map the cone's rows {c.rows} to c x'[rows], c > 0")
    return SOC(c.rows, c.bound / scale)


def transform_qp(qp: QP, T: np.ndarray) -> QP:
    """The QP in ``x'`` with ``x = T x'`` (see the module docstring)."""
    T = np.asarray(T, dtype=float)
    if T.shape != (qp.n, qp.n) or not np.isfinite(T).all():
        raise SolverInputError(f"T must be a finite ({qp.n}, {qp.n}) matrix, got {T.shape}")
    if np.linalg.matrix_rank(T) < qp.n:
        raise SolverInputError("T must be invertible")
    cones = tuple(_cone(c, T) for c in qp.cones)
    P, q, A = transform_arrays(T, qp.P, qp.q, qp.A)
    return QP.trusted(0.5 * (P + P.T), q, A, qp.l, qp.u, cones)


def restore_x(T: np.ndarray, x: np.ndarray | None) -> np.ndarray | None:
    """``x = T x'`` (``None`` stays ``None``)."""
    return None if x is None else np.asarray(T) @ x


def restore_many(T: np.ndarray | None, x: np.ndarray) -> np.ndarray:
    """``x = T x'`` of stacked problems, ``T (N, n, n)``, ``x' (N, n)`` (``T`` None: ``x'``),
    as ``T[i] @ x'[i]`` row by row; a diagonal ``T`` (``diagonal``'s) as ``x' d``, the same
    values (its other terms are exact zeros; a zero's sign aside); a ``T`` broadcast over the
    problems (stride 0) is checked once."""
    if T is None:
        return x
    one = T.ndim == 3 and T.strides[0] == 0  # one map broadcast over the problems
    T0 = T[0] if one else T
    d = np.diagonal(T0, axis1=-2, axis2=-1)
    if np.array_equal(T0, d[..., None] * np.eye(T.shape[-1])):
        return x * d
    return np.stack([T[i] @ x[i] for i in range(len(x))]).reshape(x.shape)


def restore_solution(sol: Solution, T: np.ndarray) -> Solution:
    """The solution of the original QP from one of ``transform_qp(qp, T)``: ``x = T x'``
    (and the last iterate); ``y``, objective, status and timings unchanged."""
    info = dict(sol.info)
    if info.get("iterate") is not None and len(info["iterate"]) == len(T):
        info["iterate"] = T @ info["iterate"]
    return replace(sol, x=restore_x(T, sol.x), info=info)


__all__ = ["diagonal", "restore_many", "restore_solution", "restore_x", "transform_arrays", "transform_qp",
           "whitening"]
