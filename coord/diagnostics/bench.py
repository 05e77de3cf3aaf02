"""Controller time per iteration and whole-step time on the paper's scenarios and on larger
hexagon lattices.

Each case is an episode of `coord.sim.loop.simulate` from a seeded start, ended after a fixed
number of steps (or earlier at convergence or a collision). It reports the controller's seconds
per iteration, for all robots together (as the paper's Time Per Iteration), and the whole
simulated step's (`step_median_s`: the processes, sensing and command, the world's limits and
integration, the collision test and the record's running quantities).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from coord.controllers import make_controller
from coord.controllers.base import release
from coord.diagnostics.shipped import scenario_file
from coord.errors import CoordError
from coord.sim import scenarios
from coord.sim.loop import simulate

# The paper's public code (GitHub Mikasatlx/VPFM-BioRob-EPFL) on its own scenes, seconds per
# iteration summed over all robots (its cost is centralized), the range over its four methods:
# `python benchmarks/paper_code.py --code CHECKOUT speed --modes 1 2 3 4` on this project's
# 2-core machine (results/bench.txt); most of it rebuilds shapely polygons for the distances.
PAPER_CODE_TPI = {"antipodal_10": (0.25, 0.43), "hexagons_19": (0.82, 1.38)}
PAPER_CODE_METHODS = ("vpfm", "vpf", "dsm", "safe_hdsm")  # the methods the public code has


@dataclass(frozen=True)
class Case:
    name: str
    scenario: str
    overrides: dict[str, Any]


CASES = (
    Case("antipodal_10", "antipodal.toml", {"radius": 0.9}),
    Case("hexagons_19", "dense_hexagons.toml", {"radius": 0.4}),
    Case("lattice_50", "dense_hexagons.toml", {"radius": 0.4, "n_robots": 50, "grid": 8}),
    Case("lattice_100", "dense_hexagons.toml", {"radius": 0.4, "n_robots": 100, "grid": 10}),
    Case("lattice_200", "dense_hexagons.toml", {"radius": 0.4, "n_robots": 200, "grid": 15}),
    # 18 pieces, 4 walls, the walking user and dynamic attractors (paper Sec. IV-B4)
    Case("clear_way_18", "clear_way.toml", {"attractors": "dynamic"}),
)


def time_case(case: Case, method: str = "vpfm", steps: int = 300, seed: int = 0,
              overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Seconds per controller call and per whole step over at most `steps` steps."""
    sc = scenarios.load(scenario_file(case.scenario), case.overrides)
    rng = np.random.default_rng(seed)
    world = scenarios.build(sc, rng)
    ctrl = make_controller(method, overrides)
    try:
        ctrl.reset(world, rng)
        ep = simulate(world, ctrl, sc.dt, steps)
        workers = int(getattr(ctrl, "workers", 1))  # solver processes (CBF-MPC's pool)
    finally:
        release(ctrl)
    times, step = ep.controller_seconds, ep.step_seconds
    calls = [c for c in ep.solver_calls if not c.get("warmup")]  # the reset's are untimed
    solves = [c["solve_s"] for c in calls if "solve_s" in c]
    python = [c["python_s"] for c in calls if "python_s" in c]
    row = {"case": case.name, "method": method, "n_robots": world.n, "steps": len(times),
           "tpi_median_s": float(np.median(times)), "tpi_mean_s": float(times.mean()),
           "tpi_p95_s": float(np.percentile(times, 95)),
           "step_median_s": float(np.median(step)), "step_p95_s": float(np.percentile(step, 95)),
           "outcome": ep.record["outcome"]}
    if solves:
        row["solve_median_s"] = float(np.median(solves))
        # of the controller time, on each of its solver processes
        row["solve_share"] = float(np.sum(solves) / (times.sum() * workers))
        row["workers"] = workers
    if python:
        row["python_median_s"] = float(np.median(python))
        row["python_share"] = float(np.sum(python) / times.sum())
    if case.name in PAPER_CODE_TPI and method in PAPER_CODE_METHODS:
        lo, hi = PAPER_CODE_TPI[case.name]
        row["speedup_vs_paper_code"] = [lo / row["tpi_median_s"], hi / row["tpi_median_s"]]
    return row


def select_cases(names: list[str] | None) -> tuple[Case, ...]:
    """The cases of these names (all when None); an unknown name is a CoordError."""
    if not names:
        return CASES
    known = {c.name: c for c in CASES}
    for name in names:
        if name not in known:
            raise CoordError(f"unknown case {name!r}; known: {', '.join(known)}", field="case")
    return tuple(known[n] for n in dict.fromkeys(names))


def run(methods: list[str], steps: int = 300, cases: tuple[Case, ...] = CASES,
        overrides: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """`time_case` of every method on every case, the methods' configs with `overrides`."""
    return [time_case(case, m, steps, overrides=overrides or None) for m in methods
            for case in cases]


def format_rows(rows: list[dict[str, Any]]) -> str:
    head = (f"{'case':<14}{'method':<12}{'N':>5}{'ctrl ms':>11}{'p95 ms':>9}{'ms/robot':>10}"
            f"{'step ms':>9}")
    lines = [head + "  vs paper's code"]
    solve_note = any("solve_median_s" in r for r in rows)
    for r in rows:
        vs = r.get("speedup_vs_paper_code")
        lines.append(f"{r['case']:<14}{r['method']:<12}{r['n_robots']:>5}"
                     f"{1e3 * r['tpi_median_s']:>11.3f}{1e3 * r['tpi_p95_s']:>9.3f}"
                     f"{1e3 * r['tpi_median_s'] / r['n_robots']:>10.4f}"
                     f"{1e3 * r['step_median_s']:>9.3f}"
                     + (f"  {vs[0]:.0f}-{vs[1]:.0f}x faster" if vs else "")
                     + (f"  median solve per robot {1e3 * r['solve_median_s']:.1f} ms"
                        if "solve_median_s" in r else "")
                     + (f" ({100 * r['solve_share']:.0f} % of the time in solves"
                        + (f" on each of {r['workers']} solver processes"
                           if r.get("workers", 1) > 1 else "")
                        + f", {100 * r['python_share']:.0f} % in the work around them)"
                        if "python_share" in r else ""))
    if solve_note:
        lines.append("(median solve per robot: the median of the per-robot solver calls)")
    return "\n".join(lines)
