"""`coord profile`: every QP back-end on the same recorded set of VPFM-QP problems.

The problems are recorded from a seeded dense-hexagon episode (every robot's QP at every
step, safety rows and speed cone on). Each back-end solves them all; back-ends without cones
get the inscribed K-gon form. The reference is Clarabel at high accuracy on the same form.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from coord import scenario as scenarios
from coord.controllers import make_controller

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "dense_hexagons.toml"


def record_problems(steps: int = 40, seed: int = 0, radius: float = 0.4) -> list:
    """The VPFM-QP problems of `steps` closed-loop steps (osqp driving the episode)."""
    sc = scenarios.load(SCENARIO, {"radius": radius})
    rng = np.random.default_rng(seed)
    world = scenarios.build(sc, rng)
    ctrl = make_controller("vpfm_qp", {"solver": "clarabel"})
    ctrl.reset(world, rng)
    out = []
    for k in range(steps):
        out += ctrl.problems(world)
        world.step(ctrl.command(world, k * sc.dt).velocities, sc.dt)
    return out


def profile(backends: list[str] | None = None, steps: int = 40, seed: int = 0,
            kgon_sides: int = 16) -> list[dict[str, Any]]:
    import solvers

    problems = record_problems(steps, seed)
    polygonal = [solvers.replace_cones(qp, k=kgon_sides, kind="inscribed") for qp in problems]
    reference = solvers.make_solver("clarabel", "high_accuracy")
    refs = {"cone": [reference.solve(qp) for qp in problems],
            "kgon": [reference.solve(qp) for qp in polygonal]}
    rows = []
    for name in backends or solvers.available():
        form = "cone" if name in ("clarabel", "cvxpy-clarabel") else "kgon"
        qps = problems if form == "cone" else polygonal
        solver = solvers.make_solver(name, "default")
        sols = [solver.solve(qp) for qp in qps]
        summary = solvers.summarize(sols)
        dev = [float(np.abs(s.x - r.x).max()) for s, r in zip(sols, refs[form])
               if s.status.ok and r.status.ok]
        rows.append({"backend": name, "form": form, "problems": len(qps),
                     "build_s": summary["build_time_total_s"],
                     "solve_median_s": summary["solve_median_s"],
                     "solve_p95_s": summary["solve_p95_s"],
                     "iterations_median": summary["iterations_median"],
                     "failures": summary["failures"],
                     "max_dev": max(dev) if dev else None})
    return rows


def format_rows(rows: list[dict[str, Any]]) -> str:
    head = (f"{'backend':<16}{'form':<6}{'build ms':>10}{'median us':>11}{'p95 us':>9}"
            f"{'iters':>7}{'fail':>6}{'max dev':>10}")
    lines = [head]
    for r in rows:
        it = "-" if r["iterations_median"] is None else f"{r['iterations_median']:.0f}"
        dev = "-" if r["max_dev"] is None else f"{r['max_dev']:.1e}"
        lines.append(f"{r['backend']:<16}{r['form']:<6}{1e3 * r['build_s']:>10.2f}"
                     f"{1e6 * r['solve_median_s']:>11.1f}{1e6 * r['solve_p95_s']:>9.1f}"
                     f"{it:>7}{r['failures']:>6}{dev:>10}")
    return "\n".join(lines)
