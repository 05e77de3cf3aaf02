"""``ClarabelSolver.solve_stack``: ``solve_batch`` on a ``Stack`` without per-problem objects.

The problems are grouped by structure as ``solve_batch`` groups them (first appearance
first); a group whose block-diagonal native solver is cached gets the same ``update`` and
``solve`` calls as ``solve_batch`` makes, with the data built for the whole group at once
(the same values in the same order: x, y, status and iterations are bit for bit those of
``solve_batch``); everything else (a new structure, a single problem, a failed block) goes
through the per-problem path of ``solve_batch`` itself.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from solvers._common import clock, split_time
from solvers.base import Solution, Status
from solvers.stack import Stack, objectives

if TYPE_CHECKING:
    from solvers.clarabel_ import ClarabelSolver, _Layout


def groups(stack: Stack) -> list[list[int]]:
    """Indices of the problems of each structure (row kinds, cone rows), in order of first
    appearance."""
    n = len(stack)
    if stack.m:
        kinds = np.concatenate([stack.l == stack.u, np.isfinite(stack.u),
                                np.isfinite(stack.l)], 1)
    else:
        kinds = np.zeros((n, 0), bool)
    cones = [tuple(c.rows for c in stack.cone(i)) for i in range(n)]
    if (kinds == kinds[:1]).all() and cones.count(cones[0]) == n:
        return [list(range(n))]
    out: dict[tuple, list[int]] = {}
    for i in range(n):
        out.setdefault((kinds[i].tobytes(), cones[i]), []).append(i)
    return list(out.values())


def solve_stack(solver: ClarabelSolver, stack: Stack) -> list[Solution]:
    out: list[Solution | None] = [None] * len(stack)
    for idx in groups(stack) if len(stack) else []:
        qp0 = stack.qp(idx[0])
        layout = solver._layout(qp0)
        sols = None
        if len(idx) > 1:
            key = ("block", len(idx)) + layout.key
            native = solver._cache.get(key)
            if native is None:  # a new structure: built as solve_batch builds it
                sols = solver._solve_block(layout, [stack.qp(i) for i in idx])
            else:
                sols = _update_and_solve(solver, native, key, layout, stack, idx)
        for i, sol in zip(idx, sols or [solver.solve(stack.qp(i)) for i in idx]):
            out[i] = sol
    return [s for s in out if s is not None]


def _update_and_solve(solver: ClarabelSolver, native: Any, key: tuple, layout: _Layout,
                      stack: Stack, idx: list[int]) -> list[Solution] | None:
    """The cached block solver ``native`` updated with the group's data and solved (None:
    not solved, as ``_solve_block`` returns)."""
    from solvers.clarabel_ import _STATUS

    t0 = clock()
    k, n, r, nl = len(idx), stack.n, layout.n_rows, layout.n_lin
    sel = slice(None) if k == len(stack) else idx
    rows, cols = solver._triangle(n)
    P, q = stack.P[sel], stack.q[sel]
    kw: dict[str, Any] = {"P": P[:, rows, cols].ravel(), "q": q.ravel()}
    if r:
        Ac = np.empty((k, r, n))
        bc = np.zeros((k, r))
        if nl:
            np.multiply(layout.sign_col, stack.A[sel][:, layout.sel], out=Ac[:, :nl])
            ul = np.concatenate((stack.u[sel], stack.l[sel]), 1)
            np.multiply(layout.sign, ul[:, layout.b_at], out=bc[:, :nl])
        if nl < r:
            Ac[:, nl:] = layout.template[nl:]
        for j, at in enumerate(layout.bound_at):
            bc[:, at] = [stack.cones[i][j].bound for i in (range(k) if k == len(stack)
                                                             else idx)]
        kw["A"] = Ac.transpose(0, 2, 1).ravel()  # each problem's A_c in column order
        kw["b"] = bc.ravel()
    try:
        native.update(**kw)
        res = native.solve()
        status_name, iters = str(res.status), int(res.iterations)
        x, z = np.array(res.x, dtype=float), np.asarray(res.z, dtype=float)
    except Exception:  # noqa: BLE001  as _solve_block: dropped, solved one by one
        solver._cache.pop(key, None)
        return None
    solve_s = clock() - t0
    status = _STATUS.get(status_name, Status.OTHER)
    if not status.ok:
        return None
    xs = x.reshape(k, n)
    ys = _row_duals(layout, z.reshape(k, r), stack.m)
    obj = objectives(P, q, xs)
    share = split_time(solve_s, k)
    return [Solution(x=xs[j], status=status, y=ys[j], objective=float(obj[j]),
                     iterations=iters, build_time_s=0.0, solve_time_s=share,
                     backend=solver.name,
                     info={"native_status": status_name, "cache_hit": True, "batch_size": k})
            for j in range(k)]


def _row_duals(layout: _Layout, z: np.ndarray, m: int) -> np.ndarray:
    """``layout.row_duals`` of every problem of a group: z (k, n_rows) -> y (k, m), summed in
    the same order (equality, upper, lower sides)."""
    y = np.zeros((z.shape[0], m))
    w = layout.sign * z[:, :layout.n_lin]
    at = 0
    for part in (layout.eq, layout.up, layout.lo):
        y[:, part] += w[:, at:at + part.size]
        at += part.size
    return y
