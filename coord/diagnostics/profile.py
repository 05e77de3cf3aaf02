"""`coord profile`: every QP back-end on the same recorded set of VPFM-QP problems.

The problems are recorded from a seeded dense-hexagon episode (every robot's QP at every
step, safety rows and speed cone on, the slack handed over as rho_1 s as the controller does).
Each back-end solves them all; back-ends without cones get the inscribed K-gon form (built
by the controller, so with its whitening). The reference is Clarabel at high accuracy on the
same form; `max_dev` is the largest deviation of x = (vx, vy, omega, s) from it, in the
controller's variables.

One row per back-end with the `default` settings, one QP per call (`mode` "single"); then,
for the direct back-ends (`DIRECT`), the `realtime` profile, and for Clarabel the
block-diagonal batch of each step's QPs (`mode` "batch": per-robot time = the batch's time /
robots; OSQP's batch is a loop of single solves, so it has no batch rows).
"""

from __future__ import annotations

from typing import Any

import numpy as np

import solvers
from coord.controllers import make_controller
from coord.controllers.qp.vpfm_qp import CONE_BACKENDS
from coord.diagnostics.shipped import scenario_file
from coord.sim import scenarios

DIRECT = ("osqp", "clarabel")
BLOCK_BATCH = ("clarabel",)  # back-ends whose solve_batch is one block-diagonal problem
EXTRA = (("realtime", "single"), ("default", "batch"), ("realtime", "batch"))


def record_steps(steps: int = 40, seed: int = 0, radius: float = 0.4,
                 opts: dict[str, Any] | None = None) -> dict[str, list[tuple[list, Any]]]:
    """The VPFM-QP problems of `steps` closed-loop steps (Clarabel driving the episode) in
    both forms, "cone" and "kgon" (as the controller builds them for a back-end without
    cones): per step, the robots' QPs and their variable map T (x = T x', None: identity)."""
    sc = scenarios.load(scenario_file("dense_hexagons.toml"), {"radius": radius})
    rng = np.random.default_rng(seed)
    world = scenarios.build(sc, rng)
    ctrl = make_controller("vpfm_qp", {"solver": "clarabel", **(opts or {})})
    ctrl.reset(world, rng)
    out: dict[str, list[tuple[list, Any]]] = {"cone": [], "kgon": []}
    for k in range(steps):
        for form, rows in out.items():
            qps = ctrl.problems(world, cone=form == "cone")
            rows.append((qps, ctrl.last_map))
        world.step(ctrl.command(world, k * sc.dt).velocities, sc.dt)
    return out


def _solve(solver: Any, steps: list[tuple[list, Any]], mode: str) -> list:
    """Solutions in the controller's variables (x = T x')."""
    out = []
    for qps, T in steps:
        sols = solver.solve_batch(qps) if mode == "batch" else [solver.solve(qp) for qp in qps]
        out += sols if T is None else [solvers.restore_solution(s, t) for s, t in zip(sols, T)]
    return out


def profile(backends: list[str] | None = None, steps: int = 40, seed: int = 0,
            opts: dict[str, Any] | None = None, extra: bool = True) -> list[dict[str, Any]]:
    """Rows of `format_rows` (see the module docstring); `opts` are controller keys for the
    recording (`{"scale_slack": False}`...); `extra=False` keeps only the `default`
    single-call rows."""
    forms = record_steps(steps, seed, opts=opts)
    reference = solvers.make_solver("clarabel", "high_accuracy")
    refs = {f: _solve(reference, s, "single") for f, s in forms.items()}
    names = backends or solvers.available()
    runs = [(name, "default", "single") for name in names]
    if extra:
        runs += [(name, st, mode) for name in names if name in DIRECT for st, mode in EXTRA
                 if mode == "single" or name in BLOCK_BATCH]
    rows = []
    for name, settings, mode in runs:
        form = "cone" if name in CONE_BACKENDS else "kgon"
        sols = _solve(solvers.make_solver(name, settings), forms[form], mode)
        summary = solvers.summarize(sols)
        dev = [float(np.abs(s.x - r.x).max())
               for s, r in zip(sols, refs[form]) if s.status.ok and r.status.ok]
        rows.append({"backend": name, "settings": settings, "mode": mode, "form": form,
                     "problems": len(sols), "build_s": summary["build_time_total_s"],
                     "solve_median_s": summary["solve_median_s"],
                     "solve_p95_s": summary["solve_p95_s"],
                     "iterations_median": summary["iterations_median"],
                     "failures": summary["failures"],
                     "max_dev": max(dev) if dev else None})
    return rows


def format_rows(rows: list[dict[str, Any]]) -> str:
    head = (f"{'backend':<16}{'settings':<10}{'mode':<7}{'form':<6}{'build ms':>10}"
            f"{'median us':>11}{'p95 us':>9}{'iters':>7}{'fail':>6}{'max dev':>10}")
    lines = [head]
    for r in rows:
        it = "-" if r["iterations_median"] is None else f"{r['iterations_median']:.0f}"
        dev = "-" if r["max_dev"] is None else f"{r['max_dev']:.1e}"
        lines.append(f"{r['backend']:<16}{r.get('settings', 'default'):<10}"
                     f"{r.get('mode', 'single'):<7}{r['form']:<6}{1e3 * r['build_s']:>10.2f}"
                     f"{1e6 * r['solve_median_s']:>11.1f}{1e6 * r['solve_p95_s']:>9.1f}"
                     f"{it:>7}{r['failures']:>6}{dev:>10}")
    return "\n".join(lines)
