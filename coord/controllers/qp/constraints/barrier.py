"""The discrete-time control barrier row shared by the robots, walls, user and workspace blocks.

For a point p_i of robot i (reference x_i) at distance d from an object, with unit normal n
from the object's nearest point p_k toward p_i and that point's velocity v_k:

    n . (v + omega x (p_i - x_i)) + s >= n . v_k - alpha (d - d_safe) / dt,

i.e. h = d - d_safe obeys h_{t+1} >= (1 - alpha) h_t to first order within one step dt.
(`reciprocal`: -alpha (d - d_safe) / (2 dt), v_k ignored: both robots run the same row.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from coord.controllers.qp.constraints import Barrier

MAX_ROWS = 1000  # rows per robot and block: more is a typo, not a constraint


@dataclass(frozen=True)
class BarrierConfig:
    alpha: float = 0.5  # CBF decay per step, h_{t+1} >= (1 - alpha) h_t
    d_safe: float = 0.02  # CBF margin [m]
    max_rows: int = 12  # rows per robot: its nearest point pairs

    def check(self):
        if not 0 < self.alpha <= 1:
            yield "alpha", f"must lie in (0, 1], got {self.alpha}"
        if self.d_safe < 0:
            yield "d_safe", f"must be non-negative, got {self.d_safe}"
        if not 1 <= self.max_rows <= MAX_ROWS:
            yield "max_rows", f"must lie in [1, {MAX_ROWS}], got {self.max_rows}"


def nearest(i: np.ndarray, d: np.ndarray, n_robots: int, max_rows: int) -> np.ndarray:
    """Indices of the `max_rows` smallest d of each robot i, grouped by robot, nearest first."""
    order = np.argsort(i + d / (d.max(initial=0.0) + 1.0), kind="stable")  # by robot, nearest
    # first (d scaled into [0, 1): one argsort instead of a lexsort)
    owner = i[order]
    bounds = np.searchsorted(owner, np.arange(n_robots + 1))
    return order[np.arange(len(owner)) - bounds[owner] < max_rows]


def barrier_rows(cfg: BarrierConfig, ctx, i: np.ndarray, d: np.ndarray, n: np.ndarray,
                 p_i: np.ndarray, v_k: np.ndarray, slack: str,
                 reciprocal: bool = False, selected: bool = False) -> Barrier:
    """The rows above for every (i, d, n, p_i, v_k), the `max_rows` nearest of each robot
    (`selected`: the inputs are those already, as `nearest` orders them)."""
    world, lay = ctx.world, ctx.layout
    if world.dt is None:
        raise ValueError("vpfm_qp's barrier rows need world.dt (set by the simulation)")
    if not len(d):  # nothing sensed: no rows (what the arithmetic below gives, sooner)
        return Barrier(np.zeros((0, ctx.n_vars)), np.zeros(0), np.asarray(i, np.int64))
    if not selected:
        keep = nearest(i, d, world.n, cfg.max_rows)
        i, d, n, p_i, v_k = i[keep], d[keep], n[keep], p_i[keep], v_k[keep]
    a, lower = _rows(np.asarray(i, np.int64), d, n, p_i, v_k, world.poses, cfg.alpha,
                     cfg.d_safe, float(world.dt), reciprocal, ctx.n_vars, lay["vx"], lay["vy"],
                     lay["omega"], lay[slack])
    return Barrier(a, lower, i)


@numba.njit(cache=True, nogil=True)
def _rows(i, d, n, p_i, v_k, poses, alpha, d_safe, dt, reciprocal, n_vars, c_vx, c_vy,
          c_omega, c_slack):  # pragma: no cover
    """The rows a (R, n_vars) and lower bounds (R,) above, with r = p_i - x_i; n . v_k
    summed as (0 + n_x v_x) + n_y v_y (numpy's einsum order: the same bits)."""
    m = len(d)
    a = np.zeros((m, n_vars))
    lower = np.empty(m)
    for r in range(m):
        nx, ny = n[r, 0], n[r, 1]
        rx, ry = p_i[r, 0] - poses[i[r], 0], p_i[r, 1] - poses[i[r], 1]
        decay = alpha * (d[r] - d_safe) / dt
        if reciprocal:
            lower[r] = -0.5 * decay
        else:
            lower[r] = ((0.0 + nx * v_k[r, 0]) + ny * v_k[r, 1]) - decay
        a[r, c_vx], a[r, c_vy] = nx, ny
        a[r, c_omega] = ny * rx - nx * ry
        a[r, c_slack] = 1.0
    return a, lower


def obstacle_rows(prox, n_robots: int, select) -> tuple[np.ndarray, ...]:
    """The proximity rows of obstacles (neighbor >= n_robots) for which `select(j)` (j the
    obstacle index, an array) is true: (robot, distance, normal, control point)."""
    j = prox.neighbor - n_robots
    sel = (j >= 0) & select(j)
    return (prox.robot[sel], prox.distance[sel], prox.normal[sel],
            prox.points[prox.point[sel]], j[sel])
