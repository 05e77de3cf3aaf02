"""``ClarabelSolver.solve_stack``: ``solve_batch`` on a ``Stack`` without per-problem objects.

The problems are grouped by structure as ``solve_batch`` groups them (first appearance
first); a group of several problems gets the native calls ``solve_batch`` makes (its cached
block-diagonal solver updated, or a new one built from the same CSC arrays), with the data
built for the whole group at once: the same values in the same order, so x, y, status and
iterations are bit for bit those of ``solve_batch``. A single problem and a failed block go
through the per-problem path of ``solve_batch`` itself. ``solve_stack_result`` makes the same
calls and keeps x, status, iterations and times as arrays (no ``Solution`` per problem).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from solvers._common import clock, dense_pattern, native_values, split_time, upper_pattern
from solvers.base import Solution, Status
from solvers.stack import SharedCones, Stack, StackResult, objectives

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
    if isinstance(stack.cones, SharedCones):  # one cone structure
        cones = [stack.cones.rows] * n
    else:
        cones = [tuple(c.rows for c in stack.cone(i)) for i in range(n)]
    if (kinds == kinds[:1]).all() and cones.count(cones[0]) == n:
        return [list(range(n))]
    out: dict[tuple, list[int]] = {}
    for i in range(n):
        out.setdefault((kinds[i].tobytes(), cones[i]), []).append(i)
    return list(out.values())


class _Block(NamedTuple):
    """A group's joint solve: x (k, n), z (k, n_rows) (None: not read) and what every
    problem shares."""

    x: np.ndarray
    z: np.ndarray | None
    status: Status
    native_status: str
    iterations: int
    build_s: float
    solve_s: float
    hit: bool


def solve_stack(solver: ClarabelSolver, stack: Stack) -> list[Solution]:
    out: list[Solution | None] = [None] * len(stack)
    for idx in groups(stack) if len(stack) else []:
        layout = solver._layout(stack.qp(idx[0]))
        block = _solve_group(solver, layout, stack, idx, duals=True) if len(idx) > 1 else None
        sols = (_solutions(solver, layout, stack, idx, block) if block is not None
                else [solver.solve(stack.qp(i)) for i in idx])
        for i, sol in zip(idx, sols):
            out[i] = sol
    return [s for s in out if s is not None]


def solve_stack_result(solver: ClarabelSolver, stack: Stack) -> StackResult:
    """``StackResult.of(solve_stack(solver, stack))`` from the same native calls, without the
    per-problem ``Solution`` of a jointly solved group."""
    out = StackResult.empty(len(stack), stack.n)
    for idx in groups(stack) if len(stack) else []:
        layout = solver._layout(stack.qp(idx[0]))
        block = _solve_group(solver, layout, stack, idx) if len(idx) > 1 else None
        if block is None:
            for i in idx:
                out.put(i, solver.solve(stack.qp(i)))
            continue
        k = len(idx)
        out.x[idx] = block.x
        out.ok[idx] = True  # a joint solve that is not ok was re-solved one by one
        b_share, s_share = split_time(block.build_s, k), split_time(block.solve_s, k)
        if k == len(stack):  # one structure: whole lists
            out.status, out.iterations = [block.status.name] * k, [block.iterations] * k
            out.build_time_s, out.solve_time_s = [b_share] * k, [s_share] * k
            continue
        for i in idx:
            out.status[i], out.iterations[i] = block.status.name, block.iterations
            out.build_time_s[i], out.solve_time_s[i] = b_share, s_share
    return out


def _solve_group(solver: ClarabelSolver, layout: _Layout, stack: Stack, idx: list[int],
                 duals: bool = False) -> _Block | None:
    """``_solve_block``'s native calls for the group ``idx``: its cached block solver updated,
    or a new one built from the same CSC arrays ``block_diag_csc`` makes, and solved (None:
    not solved, or a status that is not ok); z is read only for ``duals``."""
    t0 = clock()
    k, n, r = len(idx), stack.n, layout.n_rows
    key = ("block", k) + layout.key
    sel = slice(None) if k == len(stack) else idx
    q = stack.q[sel]
    p_data, a_data, b = _data(solver, layout, stack, sel, idx)
    native, build = solver._cache.get(key), 0.0
    hit = native is not None
    try:
        if native is None:  # a new structure
            import clarabel

            native = clarabel.DefaultSolver(
                _block_csc(p_data, *_upper(n), k * n, k * n),
                q.ravel(), _block_csc(a_data, *dense_pattern(r, n), k * r, k * n), b.ravel(),
                layout.cones() * k, solver._settings_for(k))
            solver._cache.put(key, native)
            build, t0 = clock() - t0, clock()
        else:
            kw: dict[str, Any] = {"P": p_data, "q": q}
            if r:
                kw["A"], kw["b"] = a_data, b
            native.update(**native_values(kw))
        res = native.solve()
        status_name, iters = str(res.status), int(res.iterations)
        x = np.array(res.x, dtype=float)
        z = np.asarray(res.z, dtype=float).reshape(k, r) if duals else None
    except Exception:  # noqa: BLE001  as _solve_block: dropped, solved one by one
        solver._cache.pop(key, None)
        return None
    solve_s = clock() - t0
    status = solver.status_map.get(status_name, Status.OTHER)
    if not status.ok:
        return None
    return _Block(x.reshape(k, n), z, status, status_name, iters, build, solve_s, hit)


def _solutions(solver: ClarabelSolver, layout: _Layout, stack: Stack, idx: list[int],
               block: _Block) -> list[Solution]:
    """The ``Solution`` of every problem of a jointly solved group (``_solve_block``'s)."""
    k = len(idx)
    sel = slice(None) if k == len(stack) else idx
    xs = block.x
    ys = _row_duals(layout, block.z, stack.m)
    obj = objectives(stack.P[sel], stack.q[sel], xs)
    b_share, s_share = split_time(block.build_s, k), split_time(block.solve_s, k)
    return [Solution(x=xs[j], status=block.status, y=ys[j], objective=float(obj[j]),
                     iterations=block.iterations, build_time_s=b_share, solve_time_s=s_share,
                     backend=solver.name,
                     info={"native_status": block.native_status, "cache_hit": block.hit,
                           "batch_size": k})
            for j in range(k)]


def _data(solver: ClarabelSolver, layout: _Layout, stack: Stack, sel, idx: list[int]
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per problem of the group, the CSC data of P's upper triangle (k, n(n+1)/2), of A_c in
    column order (k, n n_rows) and b_c (k, n_rows): ``_Layout.matrices``' values."""
    k, n, r, nl = len(idx), stack.n, layout.n_rows, layout.n_lin
    rows, cols = solver._triangle(n)
    Ac = np.empty((k, r, n))
    bc = np.zeros((k, r))
    if nl:
        np.multiply(layout.sign_col, stack.A[sel][:, layout.sel], out=Ac[:, :nl])
        ul = np.concatenate((stack.u[sel], stack.l[sel]), 1)
        np.multiply(layout.sign, ul[:, layout.b_at], out=bc[:, :nl])
    if nl < r:
        Ac[:, nl:] = layout.template[nl:]
    shared = isinstance(stack.cones, SharedCones)
    for j, at in enumerate(layout.bound_at):
        bc[:, at] = stack.cones.bounds[sel, j] if shared else [stack.cones[i][j].bound
                                                                for i in idx]
    return stack.P[sel][:, rows, cols], Ac.transpose(0, 2, 1).reshape(k, -1), bc


def _upper(n: int) -> tuple[np.ndarray, np.ndarray]:
    return upper_pattern(n)[:2]


def _block_csc(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, m: int,
               n: int) -> Any:
    """``block_diag_csc`` of k blocks of one pattern (indices, indptr) with data (k, nnz)."""
    import scipy.sparse as sp

    k, nnz = data.shape
    rows = m // k if k else 0
    idx = (indices.astype(np.int64)[None] + rows * np.arange(k)[:, None]).ravel()
    ptr = np.concatenate([np.zeros(1, np.int64), (indptr[1:].astype(np.int64)[None]
                                                  + nnz * np.arange(k)[:, None]).ravel()])
    return sp.csc_matrix((data.ravel(), idx, ptr), shape=(m, n))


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
