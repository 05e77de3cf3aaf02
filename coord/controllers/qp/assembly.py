"""Stacking constraint blocks into every robot's QP (`coord.controllers.qp.constraints`).

Variables by name: "vx", "vy", "omega", then each slack a block names (once, in block order),
each with the cost rho_1 s + rho_2 s^2 and the row s >= 0. Rows, in this order: the barrier
blocks' rows (list order; each pruned of rows implied by the speed and omega boxes and padded
to the step's largest count with always-true rows 0 >= -1, so a back-end meets few problem
structures), then the slacks' rows s >= 0, then the fixed blocks' rows (list order).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from coord.controllers.qp.constraints import BASE_VARIABLES, Barrier, Context, Fixed


@dataclass
class Layout:
    """The QP's variables by name: "vx", "vy", "omega", then the blocks' slacks."""

    names: tuple[str, ...]

    @property
    def index(self) -> dict[str, int]:
        return {name: k for k, name in enumerate(self.names)}

    @property
    def slacks(self) -> tuple[str, ...]:
        return self.names[len(BASE_VARIABLES):]


def layout(blocks: list) -> Layout:
    slacks = [b.slack for b in blocks if b.slack is not None]
    return Layout(BASE_VARIABLES + tuple(dict.fromkeys(slacks)))


def box_bounds(blocks: list, world) -> tuple[np.ndarray, np.ndarray]:
    """The (N,) bounds on ||(vx, vy)|| and |omega| that some block imposes (inf: none)."""
    v = np.full(world.n, np.inf)
    w = np.full(world.n, np.inf)
    for b in blocks:
        bounds = getattr(b, "bounds", None)
        if bounds is None:
            continue
        bv, bw = bounds(world)
        if bv is not None:
            v = np.minimum(v, bv)
        if bw is not None:
            w = np.minimum(w, bw)
    return v, w


def prune(rows: Barrier, lay: dict[str, int], v_box: np.ndarray,
          w_box: np.ndarray) -> Barrier:
    """Leave out rows a x >= lo that hold for every command with ||(vx, vy)|| <= v_box,
    |omega| <= w_box and slacks >= 0: lo <= -(v_box |a_v| + w_box |a_omega|)."""
    o = rows.owner
    worst = -(v_box[o] * np.hypot(rows.a[:, lay["vx"]], rows.a[:, lay["vy"]])
              + w_box[o] * np.abs(rows.a[:, lay["omega"]]))
    keep = rows.lo > worst
    return Barrier(rows.a[keep], rows.lo[keep], o[keep])


def pad(rows: Barrier, n: int, n_vars: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Barrier rows as (N, k, n_vars), lo, hi with k the largest count of a robot; the
    missing rows of a robot are 0 >= -1."""
    bounds = np.searchsorted(rows.owner, np.arange(n + 1))
    k = int(np.diff(bounds).max(initial=0))
    a = np.zeros((n, k, n_vars))
    lo = np.full((n, k), -1.0)
    slot = np.arange(len(rows.owner)) - bounds[rows.owner]
    a[rows.owner, slot] = rows.a
    lo[rows.owner, slot] = rows.lo
    return a, lo, np.full((n, k), np.inf)


def block_rows(blocks: list, ctx: Context, prune_rows: bool) -> list[Fixed | Barrier]:
    """Every block's rows at this step, barrier rows pruned (`prune`) when `prune_rows` and
    both the speed and the omega boxes are there."""
    v_box, w_box = box_bounds(blocks, ctx.world)
    pruning = prune_rows and np.isfinite(v_box).all() and np.isfinite(w_box).all()
    out = [b.rows(ctx) for b in blocks]
    return [prune(r, ctx.layout, v_box, w_box) if pruning and isinstance(r, Barrier) else r
            for r in out]


def assemble(blocks: list, ctx: Context, prune_rows: bool):
    """(A (N, m, n), lo, hi, cones per robot) of all blocks at this step."""
    lay, nv, n = ctx.layout, ctx.n_vars, ctx.world.n
    parts_a, parts_lo, parts_hi, fixed = [], [], [], []
    for out in block_rows(blocks, ctx, prune_rows):
        if isinstance(out, Barrier):
            a, lo, hi = pad(out, n, nv)
            parts_a.append(a)
            parts_lo.append(lo)
            parts_hi.append(hi)
        else:
            fixed.append(out)
    for name in layout_slacks(lay):
        parts_a.append(np.broadcast_to(np.eye(nv)[lay[name]], (n, 1, nv)))  # s >= 0
        parts_lo.append(np.zeros((n, 1)))
        parts_hi.append(np.full((n, 1), np.inf))
    for out in fixed:
        parts_a.append(out.a)
        parts_lo.append(out.lo)
        parts_hi.append(out.hi)
    cones = join_cones([out.cones for out in fixed if out.cones is not None], n)
    if not parts_a:
        return np.zeros((n, 0, nv)), np.zeros((n, 0)), np.zeros((n, 0)), cones
    return (np.concatenate(parts_a, 1), np.concatenate(parts_lo, 1),
            np.concatenate(parts_hi, 1), cones)


def join_cones(parts: list, n: int) -> list[tuple] | Any:
    """Every robot's cones of the blocks' `parts` (block order): one `SharedCones` when each
    part is one, else a tuple per robot."""
    from solvers.stack import SharedCones

    if parts and all(isinstance(p, SharedCones) for p in parts):
        return SharedCones(sum((p.rows for p in parts), ()),
                           np.concatenate([p.bounds for p in parts], 1))
    cones: list[tuple] = [() for _ in range(n)]
    for part in parts:
        cones = [c + tuple(part[i]) for i, c in enumerate(cones)]
    return cones


def layout_slacks(lay: dict[str, int]) -> list[str]:
    return [name for name in lay if name not in BASE_VARIABLES]


__all__ = ["Barrier", "Context", "Fixed", "assemble", "block_rows", "box_bounds", "layout", "pad",
           "prune"]
