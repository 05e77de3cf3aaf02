"""Objective and scaled KKT residuals of a candidate solution (independent of any back-end)."""

from __future__ import annotations

import numpy as np

from solvers.base import QP


def objective(qp: QP, x: np.ndarray) -> float:
    """``0.5 x'Px + q'x``."""
    return float(0.5 * x @ qp.P @ x + qp.q @ x)


def kkt_residuals(qp: QP, x: np.ndarray, y: np.ndarray | None = None) -> dict[str, float]:
    """Scaled residuals of ``(x, y)`` for ``qp`` (``y`` in the OSQP sign convention).

    - ``primal``: largest row/cone violation over ``max(1, |Ax|_inf, |finite bounds|_inf)``;
    - ``dual``: ``|Px + q + A'y|_inf`` over ``max(1, |Px|, |q|, |A'y|)`` (``nan`` when the
      QP has cones: their multipliers are not part of ``Solution``);
    - ``complementarity``: largest ``|y_i| * slack_i`` of the side ``y_i`` points to, with
      the wrong sign (``y_i > 0`` on a row with ``u_i = inf``) counted as ``|y_i|``, scaled
      like ``dual``.
    """
    x = np.asarray(x, dtype=float)
    if y is None:
        y = np.zeros(qp.m)
    Px = qp.P @ x
    grad = Px + qp.q
    Aty = np.zeros_like(x)
    prim, comp = 0.0, 0.0
    pscale = 1.0
    if qp.m:
        A, lo, up = qp.A, qp.l, qp.u
        Ax = A @ x
        Aty = A.T @ y
        viol = np.maximum(Ax - up, 0.0) + np.maximum(lo - Ax, 0.0)
        prim = float(viol.max())
        bounds = np.concatenate([lo[np.isfinite(lo)], up[np.isfinite(up)]])
        pscale = max(1.0, float(np.abs(Ax).max()), float(np.abs(bounds).max(initial=0.0)))
        yp, ym = np.maximum(y, 0.0), np.maximum(-y, 0.0)
        fin_u, fin_l = np.isfinite(up), np.isfinite(lo)
        cu = np.where(fin_u, yp * np.abs(np.where(fin_u, up, Ax) - Ax), yp)
        cl = np.where(fin_l, ym * np.abs(Ax - np.where(fin_l, lo, Ax)), ym)
        comp = float(max(cu.max(), cl.max()))
    for c in qp.cones:
        v = float(np.linalg.norm(x[list(c.rows)])) - c.bound
        prim = max(prim, v)
        pscale = max(pscale, c.bound)
    dscale = max(1.0, float(np.abs(Px).max()), float(np.abs(qp.q).max()),
                 float(np.abs(Aty).max()))
    dual = float(np.abs(grad + Aty).max()) / dscale if not qp.cones else float("nan")
    return {"primal": prim / pscale, "dual": dual, "complementarity": comp / dscale}


def kkt_ok(qp: QP, x: np.ndarray, y: np.ndarray | None, tol: float) -> bool:
    """All finite residuals of ``kkt_residuals`` are <= ``tol`` (and ``x`` is finite)."""
    if not np.isfinite(x).all() or (y is not None and not np.isfinite(y).all()):
        return False
    r = kkt_residuals(qp, x, y)
    return all(np.isnan(v) or v <= tol for v in r.values())
