"""`coord profile --controller cbf_mpc`: every CBF-MPC NLP back-end on the same recorded NLPs.

The NLPs are recorded from a seeded Table I episode at r = 0.9 (10 antipodal polygons, IPOPT
driving it): every robot's NLP (parameters, bounds and the shifted initial guess the
controller built) at every `stride`-th of the first `steps` steps, so both the sparse start
and the dense crossing. A problem with at least `DENSE_SLOTS` active neighbour slots counts as
dense. Each back-end (and variant, `VARIANTS`) builds its solvers once for the episode's
shapes and solves every recorded problem from the recorded guess. The reference is IPOPT at
tol 1e-8; `max_dev` is the largest deviation of the first control (vx, vy, omega) from it over
the problems both solved.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from coord.controllers import make_controller
from coord.controllers.base import release
from coord.diagnostics.shipped import scenario_file
from coord.sim import scenarios

DENSE_SLOTS = 3
REFERENCE = {"ipopt.tol": 1e-8, "ipopt.acceptable_iter": 0, "ipopt.max_iter": 1000}
# hpipm's options for a real-time iteration whose QP stops at looser residuals (stationarity,
# equality, inequality, complementarity) than its speed mode's defaults
RTI_LOOSE = {"iter_max": 50, "mode": "speed", "res_g_max": 1e-1, "res_b_max": 1e-2,
             "res_d_max": 1e-2, "res_m_max": 1e-2}
# (row name, nlp_solver, solver_options)
VARIANTS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("ipopt", "ipopt", {}),
    ("fatrop", "fatrop", {}),
    ("sqp", "sqp", {}),  # hpipm
    ("sqp-qrqp", "sqp", {"qpsol": "qrqp"}),
    ("rti", "rti", {}),  # one full SQP step from the shifted guess (`backends/rti.py`)
    ("rti-loose", "rti", {"qpsol_options": {"hpipm": RTI_LOOSE}}),  # its QP to looser residuals
)
# the rows run by default: sqp-qrqp (dense active set) took 1.8 s per NLP here, minutes for
# the set; ask for it with --backend sqp-qrqp
DEFAULT = ("ipopt", "fatrop", "sqp", "rti")


def record(steps: int = 60, stride: int = 6, seed: int = 0, radius: float = 0.9,
           opts: dict[str, Any] | None = None) -> tuple[Any, list[dict[str, Any]]]:
    """The seeded episode's world (at its start) and its recorded NLPs: per problem the robot,
    the step, the phase and the solver arguments."""
    sc = scenarios.load(scenario_file("antipodal.toml"), {"radius": radius})
    rng = np.random.default_rng(seed)
    world = scenarios.build(sc, rng)
    ctrl = make_controller("cbf_mpc", opts or {})
    world.dt = sc.dt
    rows: list[dict[str, Any]] = []
    try:
        ctrl.reset(world, rng)
        for k in range(steps):
            if k % stride == 0:
                ctrl.record_args = []
            cmd = ctrl.command(world, k * sc.dt)
            if k % stride == 0:
                for (i, args), call in zip(ctrl.record_args, cmd.info.solver_calls):
                    rows.append({"robot": i, "step": k, "args": args,
                                 "phase": "dense" if call["slots"] >= DENSE_SLOTS else "sparse"})
                ctrl.record_args = None
            world.step(cmd.velocities, sc.dt)
    finally:
        release(ctrl)
    return scenarios.build(sc, np.random.default_rng(seed)), rows


def _solve_all(name: str, backend: str, options: dict[str, Any], world: Any,
               problems: list[dict[str, Any]]) -> tuple[float, list[Any]]:
    ctrl = make_controller("cbf_mpc", {"nlp_solver": backend, "solver_options": options})
    outs = []
    try:
        ctrl.reset(world, np.random.default_rng(0))
        # the build time of the episode's NLPs (one per shape), whoever built them first
        build_s = sum(p.build_s for p in {id(p): p for p in ctrl.problems}.values())
        for rec in problems:
            prob = ctrl.problems[rec["robot"]]
            out = prob.backend.solve(prob.solvers["cold"], dict(rec["args"]), prob)
            outs.append((out, prob.u_idx[0]))
    finally:
        release(ctrl)
    return build_s, outs


def profile(variants: list[str] | None = None, steps: int = 60, stride: int = 6,
            seed: int = 0) -> Iterator[dict[str, Any]]:
    """One row per back-end variant (see the module docstring), yielded as each finishes."""
    world, problems = record(steps, stride, seed)
    _, ref = _solve_all("reference", "ipopt", REFERENCE, world, problems)
    chosen = [v for v in VARIANTS if v[0] in (variants or DEFAULT)]
    for name, backend, options in chosen:
        build_s, outs = _solve_all(name, backend, options, world, problems)
        solve = np.array([o.solve_s for o, _ in outs])
        dev = {"sparse": [], "dense": []}
        for rec, (o, u), (r, _) in zip(problems, outs, ref):
            if o.ok and r.ok:
                dev[rec["phase"]].append(float(np.abs(o.x[u] - r.x[u]).max()))
        every = dev["sparse"] + dev["dense"]
        iters = [o.iterations for o, _ in outs]
        yield {
            "backend": name, "nlp_solver": backend, "options": options,
            "problems": len(outs),
            "dense_problems": sum(r["phase"] == "dense" for r in problems),
            "build_s": build_s, "solve_median_s": float(np.median(solve)),
            "solve_p95_s": float(np.percentile(solve, 95)),
            "solve_mean_s": float(solve.mean()),
            "iterations_median": float(np.median(iters)),
            "failures": sum(not o.ok for o, _ in outs),
            "reference_failures": sum(not r.ok for r, _ in ref),
            "max_dev": max(every) if every else None,
            "median_dev": float(np.median(every)) if every else None,
            "max_dev_sparse": max(dev["sparse"]) if dev["sparse"] else None,
            "max_dev_dense": max(dev["dense"]) if dev["dense"] else None,
            "statuses": _counts(o.status for o, _ in outs)}


def _counts(items) -> dict[str, int]:
    out: dict[str, int] = {}
    for s in items:
        out[s] = out.get(s, 0) + 1
    return out


def format_rows(rows: list[dict[str, Any]]) -> str:
    head = (f"{'backend':<15}{'problems':>9}{'build s':>9}{'median ms':>11}{'p95 ms':>9}"
            f"{'mean ms':>9}{'iters':>7}{'fail':>6}{'max dev':>10}{'median dev':>11}")
    lines = [head]
    for r in rows:
        dev = "-" if r["max_dev"] is None else f"{r['max_dev']:.1e}"
        mid = "-" if r.get("median_dev") is None else f"{r['median_dev']:.1e}"
        lines.append(f"{r['backend']:<15}{r['problems']:>9}{r['build_s']:>9.2f}"
                     f"{1e3 * r['solve_median_s']:>11.2f}{1e3 * r['solve_p95_s']:>9.2f}"
                     f"{1e3 * r['solve_mean_s']:>9.2f}{r['iterations_median']:>7.0f}"
                     f"{r['failures']:>6}{dev:>10}{mid:>11}")
    if rows:
        lines.append(f"({rows[0]['problems']} NLPs of a seeded Table I r = 0.9 episode, "
                     f"{rows[0]['dense_problems']} of them dense; max dev: first control vs "
                     f"IPOPT at tol 1e-8, which failed on {rows[0]['reference_failures']})")
    return "\n".join(lines)
