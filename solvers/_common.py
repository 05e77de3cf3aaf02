"""Helpers shared by the back-ends: dense CSC patterns, stdout silencing, result assembly.

Sparsity: ``QP.P`` and ``QP.A`` are dense arrays, so their pattern is dense (upper triangle
of P, every entry of A). Explicit zeros stay structural, so a coefficient passing through
0 does not change the pattern and a cached native solver can be updated instead of rebuilt.
"""

from __future__ import annotations

import io
import sys
import time
from collections import OrderedDict
from typing import Any

import numpy as np

from solvers.base import QP, Solution, Status
from solvers.kkt import objective


class _NullWriter(io.TextIOBase):
    """A text sink that drops everything (stateless)."""

    def write(self, s: str) -> int:
        return len(s)


_NULL = _NullWriter()


class quiet_stdout:  # used like a function: ``with quiet_stdout(...):``
    """Drop Python-level stdout inside the block (osqp / casadi print through ``sys.stdout``).

    The block swaps ``sys.stdout`` for a null writer, so output of other threads in that
    window is dropped too. A plain class: ~0.3 us per block, where
    ``contextlib.redirect_stdout`` under ``@contextmanager`` cost ~5 us per solver call.
    """

    __slots__ = ("enabled", "saved")

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.saved: Any = None

    def __enter__(self) -> None:
        if self.enabled:
            self.saved, sys.stdout = sys.stdout, _NULL

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            sys.stdout = self.saved


def upper_pattern(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dense upper-triangular CSC pattern of an (n, n) matrix.

    Returns ``(indices, indptr, rows, cols)``: ``P[rows, cols]`` is the CSC data vector.
    """
    cols, rows = np.tril_indices(n)  # pairs (col >= row), sorted by col then row
    indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
    return rows.astype(np.int64), indptr.astype(np.int64), rows, cols


def dense_pattern(m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Dense CSC pattern ``(indices, indptr)`` of an (m, n) matrix (data = ``M.ravel("F")``)."""
    indices = np.tile(np.arange(m, dtype=np.int64), n)
    indptr = np.arange(n + 1, dtype=np.int64) * m
    return indices, indptr


def dense_csc(M: np.ndarray) -> Any:
    """``scipy.sparse.csc_matrix`` of ``M`` keeping every entry (zeros too) as structural."""
    import scipy.sparse as sp

    m, n = M.shape
    indices, indptr = dense_pattern(m, n)
    return sp.csc_matrix((np.asarray(M, dtype=float).ravel(order="F"), indices, indptr),
                         shape=(m, n))


def upper_csc(P: np.ndarray) -> Any:
    """Upper triangle of ``P`` as a CSC matrix with a dense upper pattern."""
    import scipy.sparse as sp

    n = P.shape[0]
    indices, indptr, rows, cols = upper_pattern(n)
    return sp.csc_matrix((P[rows, cols], indices, indptr), shape=(n, n))


def finish(
    qp: QP,
    backend: str,
    status: Status,
    x: Any,
    y: Any,
    *,
    iterations: int | None,
    build_time_s: float,
    solve_time_s: float,
    info: dict[str, Any],
) -> Solution:
    """Assemble a ``Solution``: x/y/objective only when ``status.ok``, last iterate in info."""
    if status.ok:
        xa = np.array(x, dtype=float).reshape(qp.n)
        ya = None if y is None else np.array(y, dtype=float).reshape(qp.m)
        obj: float | None = objective(qp, xa)
    else:
        if x is not None:
            info["iterate"] = np.array(x, dtype=float).reshape(-1)
        xa, ya, obj = None, None, None
    return Solution(
        x=xa,
        status=status,
        y=ya,
        objective=obj,
        iterations=iterations,
        build_time_s=build_time_s,
        solve_time_s=solve_time_s,
        backend=backend,
        info=info,
    )


class LRUCache(OrderedDict):
    """Native solvers kept by problem shape: `get` marks a hit as most recent, `put` drops
    the least recently used beyond `size`."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.size = size

    def get(self, key: Any, default: Any = None) -> Any:
        if key not in self:
            return default
        self.move_to_end(key)
        return self[key]

    def put(self, key: Any, value: Any) -> None:
        self[key] = value
        self.move_to_end(key)
        while len(self) > self.size:
            self.popitem(last=False)


def native_values(arrays: dict[str, np.ndarray]) -> dict[str, memoryview]:
    """Float arrays as flat C-order memoryviews for a native ``update``: the same values,
    read ~3x faster than from an ndarray by bindings that take a sequence of floats (Clarabel
    0.11: 0.19 ms instead of 0.55 ms for the data of 200 controller QPs)."""
    return {k: memoryview(np.ascontiguousarray(a, dtype=float).reshape(-1))
            for k, a in arrays.items()}


def clock() -> float:
    """``time.perf_counter`` (one name for every back-end)."""
    return time.perf_counter()


def block_diag_csc(mats: list[Any]) -> Any:
    """Block-diagonal CSC of CSC blocks, keeping explicit zeros.

    Its data vector is the concatenation of the blocks' data vectors, so a block solver can
    be updated with ``np.concatenate([block data ...])``.
    """
    import scipy.sparse as sp

    data, indices, indptr = [], [], [np.zeros(1, dtype=np.int64)]
    r0 = nnz = ncols = 0
    for M in mats:
        data.append(M.data)
        indices.append(M.indices.astype(np.int64) + r0)
        indptr.append(M.indptr[1:].astype(np.int64) + nnz)
        r0 += M.shape[0]
        nnz += M.nnz
        ncols += M.shape[1]
    return sp.csc_matrix((np.concatenate(data), np.concatenate(indices),
                          np.concatenate(indptr)), shape=(r0, ncols))


def split_time(total: float, k: int) -> float:
    """Per-problem share of a time measured for a batch of ``k`` problems."""
    return total / k if k else 0.0
