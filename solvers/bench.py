"""Per-call timings of every back-end on controller-like 3-4 variable QPs.

``python -m solvers.bench [n_problems]`` prints one line per (back-end, case). Cases:

- ``unconstrained``: n = 3, ``min ||W (M xi - b)||^2`` (P = 2 M'W^2M, q = -2 M'W^2 b);
- ``rows``: n = 4 (vx, vy, omega, s), 8 rows: an omega box, 6 safety rows
  ``n_j . (vx, vy) - s <= h_j`` and ``s >= 0``, slack penalty ``rho s^2 + c s``;
- ``rows+cone``: ``rows`` plus ``||(vx, vy)|| <= v_max``; back-ends without cones get the
  inscribed 16-gon instead (reported as ``NAME+kgon16``).

All QPs of a case share one shape, so every back-end builds once and then updates.
Timing is wall-clock on a shared machine: compare medians, not single calls.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from solvers.base import QP, SOC, Status
from solvers.polygon import replace_cones
from solvers.profile import summarize
from solvers.registry import available, make_solver

CASES = ("unconstrained", "rows", "rows+cone")


def controller_qp(rng: np.random.Generator, case: str = "rows", n_safety: int = 6,
                  v_max: float = 1.0, omega_max: float = 1.0) -> QP:
    """A random QP shaped like the controller's (see module docstring)."""
    pts = rng.uniform(-0.5, 0.5, size=(3, 2))
    M = np.zeros((6, 3))
    for i, (px, py) in enumerate(pts):
        M[2 * i] = [1.0, 0.0, -py]
        M[2 * i + 1] = [0.0, 1.0, px]
    w2 = rng.uniform(0.25, 4.0, size=6)
    b = rng.normal(scale=1.0, size=6)
    P3 = 2.0 * M.T @ (w2[:, None] * M)
    q3 = -2.0 * M.T @ (w2 * b)
    if case == "unconstrained":
        return QP(P3, q3)
    P = np.zeros((4, 4))
    P[:3, :3] = P3
    P[3, 3] = 2.0 * 100.0
    q = np.concatenate([q3, [10.0]])
    ang = rng.uniform(0, 2 * np.pi, size=n_safety)
    G = np.zeros((n_safety + 2, 4))
    G[0, 2] = 1.0
    G[1:-1, 0], G[1:-1, 1], G[1:-1, 3] = np.cos(ang), np.sin(ang), -1.0
    G[-1, 3] = 1.0
    lo = np.concatenate([[-omega_max], np.full(n_safety, -np.inf), [0.0]])
    up = np.concatenate([[omega_max], rng.uniform(-0.2, 0.8, size=n_safety), [np.inf]])
    cones = (SOC((0, 1), v_max),) if case == "rows+cone" else ()
    return QP(P, q, G, lo, up, cones)


def _time_backend(name: str, qps: Sequence[QP], case: str) -> dict[str, Any] | None:
    try:
        solver = make_solver(name, "default")
    except ImportError:
        return None
    label = name
    first = solver.solve(qps[0])
    if first.status is Status.UNSUPPORTED:
        if case != "rows+cone" or name == "lstsq":
            return None
        qps = [replace_cones(qp, 16) for qp in qps]
        label = f"{name}+kgon16"
        first = solver.solve(qps[0])
    sols = [first] + [solver.solve(qp) for qp in qps[1:]]
    s = summarize(sols)
    us = 1e6
    return {
        "backend": label, "case": case, "n": qps[0].n, "m": qps[0].m, "problems": len(qps),
        "solve_median_us": s["solve_median_s"] * us, "solve_p95_us": s["solve_p95_s"] * us,
        "solve_sgm_us": s["solve_sgm_s"] * us, "build_first_us": sols[0].build_time_s * us,
        "build_total_us": s["build_time_total_s"] * us,
        "iterations_median": s["iterations_median"], "failures": s["failures"],
    }


def run(n_problems: int = 1000, seed: int = 0, backends: Sequence[str] | None = None,
        cases: Sequence[str] = CASES) -> list[dict[str, Any]]:
    """Time each back-end on ``n_problems`` random QPs per case; one dict per pair.

    Dict keys: backend, case, n, m, problems, solve_median_us, solve_p95_us, solve_sgm_us,
    build_first_us, build_total_us, iterations_median, failures. Back-ends whose library
    is missing, or that cannot take a case, are left out.
    """
    import scipy.sparse  # noqa: F401  (imported lazily by back-ends: keep it out of build1)

    out = []
    for case in cases:
        rng = np.random.default_rng(seed)
        qps = [controller_qp(rng, case) for _ in range(n_problems)]
        for name in backends if backends is not None else available():
            row = _time_backend(name, qps, case)
            if row is not None:
                out.append(row)
    return out


def format_rows(rows: Sequence[dict[str, Any]]) -> str:
    """A fixed-width table of ``run`` output."""
    head = f"{'backend':24s} {'case':14s} {'median':>9s} {'p95':>9s} {'sgm':>9s} " \
           f"{'build1':>9s} {'iters':>6s} {'fail':>5s}"
    lines = [head + "   (us)"]
    for r in rows:
        it = "-" if r["iterations_median"] is None else f"{r['iterations_median']:.0f}"
        lines.append(f"{r['backend']:24s} {r['case']:14s} {r['solve_median_us']:9.1f} "
                     f"{r['solve_p95_us']:9.1f} {r['solve_sgm_us']:9.1f} "
                     f"{r['build_first_us']:9.1f} {it:>6s} {r['failures']:5d}")
    return "\n".join(lines)


def run_batch(robots: Sequence[int] = (1, 10, 20), n_steps: int = 100, seed: int = 0,
              backends: Sequence[str] = ("osqp", "clarabel")) -> list[dict[str, Any]]:
    """Per-step time of ``solve`` in a loop vs ``solve_batch`` (block-diagonal) for
    ``robots`` controller QPs ("rows" case) per step; the first step (build) is excluded."""
    out = []
    for name in backends:
        for k in robots:
            rng = np.random.default_rng(seed)
            steps = [[controller_qp(rng, "rows") for _ in range(k)] for _ in range(n_steps + 1)]
            row: dict[str, Any] = {"backend": name, "robots": k}
            for mode in ("loop", "batch"):
                solver = make_solver(name, "default")
                call = solver.solve_batch if mode == "batch" else \
                    (lambda qps, s=solver: [s.solve(qp) for qp in qps])
                call(steps[0])
                times = []
                for qps in steps[1:]:
                    t0 = time.perf_counter()
                    call(qps)
                    times.append(time.perf_counter() - t0)
                row[f"{mode}_median_us"] = float(np.median(times)) * 1e6
            row["speedup"] = row["loop_median_us"] / row["batch_median_us"]
            out.append(row)
    return out


if __name__ == "__main__":
    print(format_rows(run(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)))
    for r in run_batch():
        print(f"{r['backend']:9s} {r['robots']:3d} robots: loop {r['loop_median_us']:8.1f} us, "
              f"batch {r['batch_median_us']:8.1f} us per step (x{r['speedup']:.2f})")
