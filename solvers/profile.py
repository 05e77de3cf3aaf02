"""Aggregate per-call timings and statuses of a list of solutions."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from solvers.base import Solution

SGM_SHIFT_S = 10e-6
"""Shift of the shifted geometric mean: ``exp(mean(log(t + s))) - s`` with ``s = 10 us``,
so that sub-microsecond calls do not dominate the mean the way they would in a plain
geometric mean (the usual benchmarking convention, with a shift near the smallest times
of interest)."""


def shifted_geometric_mean(values: Sequence[float], shift: float = SGM_SHIFT_S) -> float:
    """``exp(mean(log(v + shift))) - shift``; nan for an empty sequence."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return float("nan")
    return float(np.exp(np.mean(np.log(v + shift))) - shift)


def summarize(solutions: Sequence[Solution]) -> dict[str, Any]:
    """Timing and status summary (times in seconds).

    Keys: ``n``; ``build_time_total_s`` (sum of ``build_time_s``); ``solve_median_s``,
    ``solve_p95_s``, ``solve_sgm_s`` (shifted geometric mean, shift ``SGM_SHIFT_S``) and
    ``solve_max_s`` of ``solve_time_s``; ``total_median_s`` of build + solve;
    ``iterations_median`` (over solutions reporting iterations, else None); ``failures``
    (status not ok); ``status_counts`` (status name -> count). UNSUPPORTED results count as
    failures and their (zero) times are included as reported.
    """
    solve = np.array([s.solve_time_s for s in solutions], dtype=float)
    total = solve + np.array([s.build_time_s for s in solutions], dtype=float)
    iters = [s.iterations for s in solutions if s.iterations is not None]
    nan = float("nan")
    return {
        "n": len(solutions),
        "build_time_total_s": float(sum(s.build_time_s for s in solutions)),
        "solve_median_s": float(np.median(solve)) if solve.size else nan,
        "solve_p95_s": float(np.percentile(solve, 95)) if solve.size else nan,
        "solve_sgm_s": shifted_geometric_mean(solve),
        "solve_max_s": float(solve.max()) if solve.size else nan,
        "total_median_s": float(np.median(total)) if total.size else nan,
        "iterations_median": float(np.median(iters)) if iters else None,
        "failures": sum(1 for s in solutions if not s.status.ok),
        "status_counts": dict(Counter(s.status.name for s in solutions)),
    }
