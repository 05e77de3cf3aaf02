"""Neighbour candidates for sensing: ordered pairs of reference points within a reach.

`near_pairs` gives exactly the pairs of `coord.sim.geometry.candidate_pairs` (a KD-tree), found
by a sweep along x with no tree to build: the same test as scipy's KD-tree, the squared distance
against the squared reach, so a pair at the reach within rounding is kept or dropped alike.
"""

from __future__ import annotations

import numba
import numpy as np


def near_pairs(centres: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, k), i != k, sorted by i then k, whose centres lie within `reach`: the
    pairs of `candidate_pairs`."""
    if len(centres) < 2:
        return np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp)
    c = np.ascontiguousarray(centres, dtype=np.float64)
    return sweep_pairs(c, float(reach))


@numba.njit(cache=True, nogil=True)
def sweep_pairs(c, reach):  # pragma: no cover
    n = c.shape[0]
    order = np.argsort(c[:, 0])
    count = np.zeros(n, np.int64)
    _sweep(c, order, reach, count, np.empty(0, np.intp))  # pairs per robot
    start = np.zeros(n + 1, np.int64)
    start[1:] = np.cumsum(count)
    k_out = np.empty(start[n], np.intp)
    _sweep(c, order, reach, start[:-1].copy(), k_out)
    i_out = np.empty(start[n], np.intp)
    for i in range(n):
        i_out[start[i]:start[i + 1]] = i
        for a in range(start[i] + 1, start[i + 1]):  # insertion sort of i's few neighbours
            k, b = k_out[a], a
            while b > start[i] and k_out[b - 1] > k:
                k_out[b] = k_out[b - 1]
                b -= 1
            k_out[b] = k
    return i_out, k_out


@numba.njit(cache=True, nogil=True)
def _sweep(c, order, reach, at, k_out):  # pragma: no cover
    """Every pair within reach, along x in `order`: k_out[at[i]] = k, at[i] += 1 for both
    ends (an empty k_out: only count)."""
    r2 = reach * reach
    n = len(order)
    for a in range(n):
        i = order[a]
        for b in range(a + 1, n):
            j = order[b]
            dx = c[j, 0] - c[i, 0]
            if dx * dx > r2:  # every later j is farther along x
                break
            dy = c[j, 1] - c[i, 1]
            if dx * dx + dy * dy <= r2:
                if len(k_out):
                    k_out[at[i]], k_out[at[j]] = j, i
                at[i] += 1
                at[j] += 1
