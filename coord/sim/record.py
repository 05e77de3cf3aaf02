"""The record of one episode (paper Sec. IV-A): outcome, convergence, distance ratio, timing.

Conventions (the caller must follow them):

* ``first_arrival_step[i]`` is the 0-based index of the simulation step after whose
  integration robot ``i`` was first at its target (``-1``: never).  The state after step
  ``k`` is at time ``(k + 1) * dt``, so the makespan is ``(max_i first_arrival_step + 1) * dt``.
* ``dist_ratio`` is a plain ratio (1.23 means 123 %); the report shows it in percent.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coord.errors import CoordError

OUTCOMES: tuple[str, ...] = ("converged", "collision", "deadlock")
RECORD_KEYS: tuple[str, ...] = (
    "outcome", "robot_convergence", "t_conv_s", "dist_ratio", "tpi_s", "tpi_std_s", "step_s",
    "steps", "min_clearance_m", "makespan_s", "limit_interventions", "max_limit_excess",
)
# the wall-clock timings of a record (`wall_s`: the whole episode, set by its runner) and of
# its solver summary: what two runs of one episode do not share
TIMING_KEYS: tuple[str, ...] = ("tpi_s", "tpi_std_s", "step_s", "wall_s")
SOLVER_TIMING_KEYS: tuple[str, ...] = ("build_s", "solve_median_s", "solve_p95_s", "solve_max_s")
LIMIT_TOL = 1e-6  # a relative change of a command by the world's limits above this counts
_STRAIGHT_EPS = 1e-9


def _as_1d(name: str, value: Any, n: int | None, dtype: Any = float) -> np.ndarray:
    arr = np.asarray(value, dtype=dtype).reshape(-1)
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} entries, expected {n}")
    return arr


def _float_or_none(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def episode_metrics(
    *,
    outcome: str,
    steps: int,
    dt: float,
    converged_final: np.ndarray,
    path_length: np.ndarray,
    straight_distance: np.ndarray,
    first_arrival_step: np.ndarray,
    controller_seconds: np.ndarray,
    min_clearance: float,
    limit_excess: np.ndarray | None = None,
    step_seconds: np.ndarray | None = None,
) -> dict[str, Any]:
    """Return the JSON-serializable record of one episode (keys: ``RECORD_KEYS``).

    ``t_conv_s`` and ``dist_ratio`` are None unless the outcome is "converged";
    ``makespan_s`` is None if some robot never arrived; ``tpi_s`` is None for zero steps;
    ``min_clearance_m`` is None if not finite (e.g. a single robot).
    ``limit_excess`` (steps, N): per robot-step how much the world's speed and acceleration
    limits changed the command, relative to it (`World.step`); ``limit_interventions`` is the
    fraction of robot-steps above ``LIMIT_TOL``, ``max_limit_excess`` the largest (0.0 when
    not given or empty). ``step_s`` is the mean whole simulation step (sensing, command,
    limits, collision test, the record's running quantities), None when not given.
    """
    if outcome not in OUTCOMES:
        raise CoordError(f"unknown outcome {outcome!r}; expected one of {', '.join(OUTCOMES)}",
                         field="outcome")
    conv = _as_1d("converged_final", converged_final, None, bool)
    n = conv.shape[0]
    path = _as_1d("path_length", path_length, n)
    straight = _as_1d("straight_distance", straight_distance, n)
    arrival = _as_1d("first_arrival_step", first_arrival_step, n, np.int64)
    secs = _as_1d("controller_seconds", controller_seconds, None)
    converged = outcome == "converged"

    dist_ratio = None
    if converged:
        moving = straight >= _STRAIGHT_EPS
        if moving.any():
            dist_ratio = float(np.mean(path[moving] / straight[moving]))
    makespan = None
    if n and bool(np.all(arrival >= 0)):
        makespan = float((int(arrival.max()) + 1) * dt)
    excess = np.zeros(0) if limit_excess is None else np.asarray(limit_excess, float).reshape(-1)
    return {
        "outcome": outcome,
        "robot_convergence": float(conv.mean()) if n else 0.0,
        "t_conv_s": float(steps * dt) if converged else None,
        "dist_ratio": dist_ratio,
        "tpi_s": float(secs.mean()) if secs.size else None,
        "tpi_std_s": float(secs.std(ddof=1)) if secs.size > 1 else (0.0 if secs.size else None),
        "step_s": (float(np.mean(step_seconds)) if step_seconds is not None
                   and len(step_seconds) else None),
        "steps": int(steps),
        "min_clearance_m": _float_or_none(min_clearance),
        "makespan_s": makespan,
        "limit_interventions": float((excess > LIMIT_TOL).mean()) if excess.size else 0.0,
        "max_limit_excess": float(excess.max()) if excess.size else 0.0,
    }


def untimed(record: dict[str, Any]) -> dict[str, Any]:
    """A record without its wall-clock timings (what two runs of one episode share)."""
    out = {k: v for k, v in record.items() if k not in TIMING_KEYS}
    if isinstance(out.get("solver"), dict):
        out["solver"] = {k: v for k, v in out["solver"].items() if k not in SOLVER_TIMING_KEYS}
    return out


def solver_summary(calls: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Per-episode aggregate of a controller's solver calls (dicts with status, build_s,
    solve_s, iterations, slack): counts per status, build total, solve median / p95 / max,
    iterations median, largest slack (and the largest `violation` where calls carry one); None
    when the controller made no solver call."""
    if not calls:
        return None
    statuses: dict[str, int] = {}
    for c in calls:
        statuses[c["status"]] = statuses.get(c["status"], 0) + 1
    solve = np.array([c["solve_s"] for c in calls], dtype=float)
    iters = [c["iterations"] for c in calls if c.get("iterations") is not None]
    slack = [c.get("slack", 0.0) or 0.0 for c in calls]
    ok = ("SOLVED", "SOLVED_INACCURATE")
    checked = [c["violation"] for c in calls if "violation" in c]  # plans a check scored
    extra = {"violation_max": float(max(checked))} if checked else {}
    return {
        "calls": len(calls),
        "failures": sum(n for s, n in statuses.items() if s not in ok),
        "statuses": statuses,
        "build_s": float(sum(c["build_s"] for c in calls)),
        "solve_median_s": float(np.median(solve)),
        "solve_p95_s": float(np.percentile(solve, 95)),
        "solve_max_s": float(solve.max()),
        "iterations_median": float(np.median(iters)) if iters else None,
        "slack_max": float(max(slack)),
        **extra,
    }


def every_solve_failed(record: dict[str, Any]) -> bool:
    """Whether the episode's controller called a solver and every call failed (its outcome
    then says what its fallback did, not what the method does)."""
    solver = record.get("solver") or {}
    return bool(solver.get("calls")) and solver.get("failures") == solver.get("calls")
