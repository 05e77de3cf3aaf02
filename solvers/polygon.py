"""Regular K-gon rows that stand in for a 2-D cone ``||(x_i, x_j)|| <= bound`` (for osqp).

Row ``k`` is ``cos(t_k) x_i + sin(t_k) x_j <= h`` with ``t_k = 2 pi k / K``.

- **inscribed** (``h = bound cos(pi/K)``): the polygon's vertices lie on the circle, so
  the polygon is inside the disc: every feasible point satisfies the cone (conservative),
  at the price of losing up to ``bound (1 - cos(pi/K))`` of speed along the edge normals.
- **circumscribed** (``h = bound``): the edges are tangent to the circle, so the polygon
  contains the disc: it never cuts off a cone-feasible point, but a solution may violate
  the cone by up to ``bound (1/cos(pi/K) - 1)`` (at a vertex).
"""

from __future__ import annotations

import math

import numpy as np

from solvers.base import QP, SolverInputError


def _kgon_rows(rows: tuple[int, int], bound: float, k: int, n: int,
               offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = tuple(int(r) for r in rows)
    if len(rows) != 2 or rows[0] == rows[1] or min(rows) < 0 or max(rows) >= n:
        raise SolverInputError(f"rows must be two distinct indices in [0, {n}), got {rows}")
    if int(k) != k or k < 3:
        raise SolverInputError(f"k must be an integer >= 3, got {k}")
    if not (math.isfinite(bound) and bound >= 0):
        raise SolverInputError(f"bound must be finite and >= 0, got {bound}")
    t = 2.0 * math.pi * np.arange(int(k)) / k
    G = np.zeros((int(k), n))
    G[:, rows[0]] = np.cos(t)
    G[:, rows[1]] = np.sin(t)
    return G, np.full(int(k), -np.inf), np.full(int(k), bound * offset)


def inscribed_kgon_rows(rows: tuple[int, int], bound: float, k: int,
                        n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(G, l, u)`` of the regular K-gon inscribed in the disc (inside the cone)."""
    return _kgon_rows(rows, bound, k, n, math.cos(math.pi / k))


def circumscribed_kgon_rows(rows: tuple[int, int], bound: float, k: int,
                            n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(G, l, u)`` of the regular K-gon circumscribed about the disc (contains the cone)."""
    return _kgon_rows(rows, bound, k, n, 1.0)


def circumscribed_gap(bound: float, k: int) -> float:
    """Largest cone violation a circumscribed-K-gon point can have: ``bound (1/cos(pi/K) - 1)``."""
    return bound * (1.0 / math.cos(math.pi / k) - 1.0)


def replace_cones(qp: QP, k: int = 16, kind: str = "inscribed") -> QP:
    """A copy of ``qp`` where every 2-D ``SOC`` becomes K-gon rows (appended after its rows).

    ``kind`` is ``"inscribed"`` (feasible for the cone) or ``"circumscribed"``. Cones of
    another dimension raise ``SolverInputError``.
    """
    make = {"inscribed": inscribed_kgon_rows, "circumscribed": circumscribed_kgon_rows}
    if kind not in make:
        raise SolverInputError(f"kind must be 'inscribed' or 'circumscribed', got {kind!r}")
    n = qp.n
    Gs = [qp.A] if qp.m else []
    ls = [qp.l] if qp.m else []
    us = [qp.u] if qp.m else []
    for c in qp.cones:
        if len(c.rows) != 2:
            raise SolverInputError(f"only 2-D cones can become polygons, got rows {c.rows}")
        G, lo, up = make[kind](c.rows, c.bound, k, n)  # type: ignore[arg-type]
        Gs.append(G)
        ls.append(lo)
        us.append(up)
    if not Gs:
        return QP(qp.P, qp.q)
    return QP(qp.P, qp.q, np.vstack(Gs), np.concatenate(ls), np.concatenate(us))


__all__ = ["circumscribed_gap", "circumscribed_kgon_rows", "inscribed_kgon_rows",
           "replace_cones"]
