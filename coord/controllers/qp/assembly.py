"""Stacking constraint blocks into every robot's QP (`coord.controllers.qp.constraints`).

Variables by name: "vx", "vy", "omega", then each slack a block names (once, in block order),
each with the cost rho_1 s + rho_2 s^2 and the row s >= 0. Rows, in this order: the barrier
blocks' rows (list order; each pruned of rows implied by the speed and omega boxes and padded
to the step's largest count with always-true rows 0 >= -1, so a back-end meets few problem
structures), then the slacks' rows s >= 0, then the fixed blocks' rows (list order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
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
    if not len(rows.lo):
        return rows
    keep = _kept(rows.a, rows.lo, rows.owner, v_box, w_box, lay["vx"], lay["vy"], lay["omega"])
    return Barrier(rows.a[keep], rows.lo[keep], rows.owner[keep])


@numba.njit(cache=True, nogil=True)
def _kept(a, lo, owner, v_box, w_box, c_vx, c_vy, c_omega):  # pragma: no cover
    """`prune`'s test per row (math.hypot: numpy's hypot, bit for bit)."""
    keep = np.empty(len(lo), np.bool_)
    for r in range(len(lo)):
        o = owner[r]
        worst = -(v_box[o] * math.hypot(a[r, c_vx], a[r, c_vy]) + w_box[o] * abs(a[r, c_omega]))
        keep[r] = lo[r] > worst
    return keep


def largest_count(rows: Barrier, n: int) -> int:
    """The largest number of rows of one robot."""
    if not len(rows.owner):
        return 0
    return int(np.bincount(rows.owner, minlength=n).max(initial=0))


@numba.njit(cache=True, nogil=True)
def _place(a, lo, at, rows_a, rows_lo, owner):  # pragma: no cover
    """Rows grouped by owner into a[owner, at + slot], lo[owner, at + slot], slot the row's
    rank within its owner's group."""
    slot, prev = -1, -1
    for r in range(len(owner)):
        o = owner[r]
        slot = slot + 1 if o == prev else 0
        prev = o
        a[o, at + slot, :] = rows_a[r]
        lo[o, at + slot] = rows_lo[r]


def block_rows(blocks: list, ctx: Context, prune_rows: bool) -> list[Fixed | Barrier]:
    """Every block's rows at this step, barrier rows pruned (`prune`) when `prune_rows` and
    both the speed and the omega boxes are there."""
    v_box, w_box = box_bounds(blocks, ctx.world)
    pruning = prune_rows and np.isfinite(v_box).all() and np.isfinite(w_box).all()
    out = [b.rows(ctx) for b in blocks]
    return [prune(r, ctx.layout, v_box, w_box) if pruning and isinstance(r, Barrier) else r
            for r in out]


def assemble(blocks: list, ctx: Context, prune_rows: bool):
    """(A (N, m, n), lo, hi, cones per robot) of all blocks at this step, written into arrays
    allocated once: each barrier block's rows padded to its largest count of a robot (a
    robot's missing rows are 0 >= -1), then the slacks' rows, then the fixed blocks'."""
    lay, nv, n = ctx.layout, ctx.n_vars, ctx.world.n
    parts = block_rows(blocks, ctx, prune_rows)
    barriers = [p for p in parts if isinstance(p, Barrier)]
    fixed = [p for p in parts if not isinstance(p, Barrier)]
    counts = [largest_count(rows, n) for rows in barriers]
    slacks = layout_slacks(lay)
    m_b, m_s = sum(counts), len(slacks)
    m = m_b + m_s + sum(out.a.shape[1] for out in fixed)
    a, lo, hi = np.zeros((n, m, nv)), np.empty((n, m)), np.empty((n, m))
    lo[:, :m_b], hi[:, :m_b + m_s] = -1.0, np.inf
    at = 0
    for rows, k in zip(barriers, counts):
        if k:
            _place(a, lo, at, rows.a, rows.lo, rows.owner)
        at += k
    for name in slacks:  # s >= 0
        a[:, at, lay[name]], lo[:, at] = 1.0, 0.0
        at += 1
    for out in fixed:
        k = out.a.shape[1]
        if k:
            a[:, at:at + k], lo[:, at:at + k], hi[:, at:at + k] = out.a, out.lo, out.hi
        at += k
    cones = join_cones([out.cones for out in fixed if out.cones is not None], n)
    return a, lo, hi, cones


def join_cones(parts: list, n: int) -> list[tuple] | Any:
    """Every robot's cones of the blocks' `parts` (block order): one `SharedCones` when each
    part is one, else a tuple per robot."""
    from solvers.stack import SharedCones

    if len(parts) == 1 and isinstance(parts[0], SharedCones):
        return parts[0]  # as joined: the same rows and bounds
    if parts and all(isinstance(p, SharedCones) for p in parts):
        return SharedCones(sum((p.rows for p in parts), ()),
                           np.concatenate([p.bounds for p in parts], 1))
    cones: list[tuple] = [() for _ in range(n)]
    for part in parts:
        cones = [c + tuple(part[i]) for i, c in enumerate(cones)]
    return cones


def layout_slacks(lay: dict[str, int]) -> list[str]:
    return [name for name in lay if name not in BASE_VARIABLES]


__all__ = ["Barrier", "Context", "Fixed", "assemble", "block_rows", "box_bounds", "largest_count",
           "layout", "prune"]
