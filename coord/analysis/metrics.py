"""The paper's aggregate statistics over episode records (Sec. IV-A): rates with Wilson
intervals, means and sample deviations (``ddof=1`` for at least two values, otherwise 0.0)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.stats import norm

from coord.errors import CoordError
from coord.sim.record import OUTCOMES


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for ``k`` successes out of ``n`` trials (``n > 0``)."""
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n > 0, got k={k}, n={n}")
    z = float(norm.ppf(0.5 + confidence / 2.0))
    p = k / n
    z2n = z * z / n
    denom = 1.0 + z2n
    center = (p + z2n / 2.0) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    lo = 0.0 if k == 0 else max(0.0, center - half)  # exact bounds at the extremes
    hi = 1.0 if k == n else min(1.0, center + half)
    return lo, hi


def mean_std(values: list[float]) -> list[float] | None:
    """``[mean, std]`` (sample std, ddof=1; 0.0 for one value) or None for no values."""
    if not values:
        return None
    arr = np.asarray(values, dtype=float)
    std = float(arr.std(ddof=1)) if arr.size > 1 else 0.0
    return [float(arr.mean()), std]


def _defined(records: list[dict[str, Any]], key: str) -> list[float]:
    out = []
    for rec in records:
        v = rec.get(key)
        if v is not None and math.isfinite(float(v)):
            out.append(float(v))
    return out


def aggregate(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate episode records (from ``episode_metrics``) of one method and setting.

    Returns ``n``; ``scr``/``coll``/``dead`` as fractions with ``<rate>_k`` counts and
    ``<rate>_ci`` 95 % Wilson intervals ``[lo, hi]``; ``rcr`` (mean robot convergence);
    ``t_conv``/``dist_ratio`` (over converged runs), ``tpi`` (all runs) and ``makespan``
    (runs where defined) as ``[mean, std]`` or None; ``min_clearance`` (min over runs or
    None); ``n_converged``. For ``n == 0`` rates and intervals are None.
    """
    n = len(records)
    for i, rec in enumerate(records):
        if rec.get("outcome") not in OUTCOMES:
            raise CoordError(f"unknown outcome {rec.get('outcome')!r}",
                             field=f"records[{i}].outcome")
    agg: dict[str, Any] = {"n": n}
    for name, outcome in (("scr", "converged"), ("coll", "collision"), ("dead", "deadlock")):
        k = sum(1 for rec in records if rec["outcome"] == outcome)
        agg[f"{name}_k"] = k
        agg[name] = k / n if n else None
        agg[f"{name}_ci"] = list(wilson_interval(k, n)) if n else None
    converged = [rec for rec in records if rec["outcome"] == "converged"]
    agg["n_converged"] = len(converged)
    rcr = _defined(records, "robot_convergence")
    agg["rcr"] = float(np.mean(rcr)) if rcr else None
    agg["t_conv"] = mean_std(_defined(converged, "t_conv_s"))
    agg["dist_ratio"] = mean_std(_defined(converged, "dist_ratio"))
    agg["tpi"] = mean_std(_defined(records, "tpi_s"))
    clear = _defined(records, "min_clearance_m")
    agg["min_clearance"] = min(clear) if clear else None
    agg["makespan"] = mean_std(_defined(records, "makespan_s"))
    return agg
