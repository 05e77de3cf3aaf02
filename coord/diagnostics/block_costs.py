"""`coord bench --blocks`: the time each constraint block adds to VPFM-QP, measured fairly.

Every variant (VPFM; VPFM-QP with no blocks, with the default blocks one at a time left out,
with the default blocks, and with each other block added) is timed on the same world state at
every step, one after another, so a busy machine slows all of them alike; the world follows
the default VPFM-QP. The scenario gets the public code's acceleration limits (10 m/s^2,
10 rad/s^2) so that `accel` has rows. A block's cost is the median time with it minus the
median time without it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from coord.controllers import make_controller
from coord.controllers.qp import constraints
from coord.controllers.qp.vpfm_qp import DEFAULT_CONSTRAINTS
from coord.diagnostics.bench import Case
from coord.diagnostics.shipped import scenario_file
from coord.sim import scenarios

LIMITS = {"accel_max": 10.0, "alpha_max": 10.0}
EXTRA_BLOCKS = ("accel", "user_lane", "wheels", "workspace")  # the blocks off by default


def variants() -> dict[str, tuple[str, dict[str, Any]]]:
    out: dict[str, tuple[str, dict[str, Any]]] = {
        "vpfm": ("vpfm", {}), "no blocks": ("vpfm_qp", {"constraints": []})}
    for name in DEFAULT_CONSTRAINTS:
        out[f"default - {name}"] = ("vpfm_qp", {"constraints": [
            b for b in DEFAULT_CONSTRAINTS if b != name]})
    out["default"] = ("vpfm_qp", {})
    for name in EXTRA_BLOCKS:
        if name in constraints.known() and name not in DEFAULT_CONSTRAINTS:
            out[f"default + {name}"] = ("vpfm_qp", {"constraints": [*DEFAULT_CONSTRAINTS,
                                                                     name]})
    return out


def block_costs(case: Case, steps: int = 100, seed: int = 0) -> list[dict[str, Any]]:
    """One row per variant: median and p95 seconds per iteration, and the block's cost."""
    sc = scenarios.load(scenario_file(case.scenario), {**case.overrides, **LIMITS})
    rng = np.random.default_rng(seed)
    world = scenarios.build(sc, rng)
    world.dt = sc.dt
    ctrls = {}
    for label, (method, opts) in variants().items():
        ctrls[label] = make_controller(method, opts)
        ctrls[label].reset(world, np.random.default_rng(seed))
        ctrls[label].command(world, 0.0)  # loads compiled kernels, builds solvers
    times: dict[str, list[float]] = {label: [] for label in ctrls}
    for k in range(steps):
        move = None
        for label, ctrl in ctrls.items():
            t0 = time.perf_counter()
            cmd = ctrl.command(world, k * sc.dt)
            times[label].append(time.perf_counter() - t0)
            if label == "default":
                move = cmd.velocities
        world.step(move, sc.dt)
    med = {label: float(np.median(t)) for label, t in times.items()}
    rows = []
    for label, t in times.items():
        row = {"case": case.name, "variant": label, "n_robots": world.n, "steps": steps,
               "tpi_median_s": med[label], "tpi_p95_s": float(np.percentile(t, 95)),
               "vs_default": med[label] / med["default"]}
        if label.startswith("default - "):
            row["block"], row["block_cost_s"] = label[10:], med["default"] - med[label]
        elif label.startswith("default + "):
            row["block"], row["block_cost_s"] = label[10:], med[label] - med["default"]
        rows.append(row)
    return rows


def format_rows(rows: list[dict[str, Any]]) -> str:
    head = (f"{'case':<14}{'variant':<22}{'N':>5}{'median ms':>11}{'p95 ms':>9}"
            f"{'x default':>11}{'block ms':>10}")
    lines = [head]
    for r in rows:
        cost = f"{1e3 * r['block_cost_s']:>10.3f}" if "block_cost_s" in r else ""
        lines.append(f"{r['case']:<14}{r['variant']:<22}{r['n_robots']:>5}"
                     f"{1e3 * r['tpi_median_s']:>11.3f}{1e3 * r['tpi_p95_s']:>9.3f}"
                     f"{r['vs_default']:>11.2f}{cost}")
    return "\n".join(lines)
