"""`robots`: a discrete-time barrier row per nearest point pair with a sensed robot.

For robot i and neighbour k with nearest points p_i on R_i, p_k on R_k (from the control-point
rows read both ways, `point_pairs`; exact for polygons, whose vertices are control points),
d = |p_i - p_k|, n = (p_i - p_k) / d and v_k(p_k) = v_k + omega_k x (p_k - x_k) (k's last
command, taken as known):

    n . (v + omega x (p_i - x_i)) + s >= n . v_k(p_k) - alpha (d - d_safe) / dt,

the `max_rows` nearest pairs per robot. `reciprocal`: the right side is -alpha (d - d_safe) /
(2 dt) (each robot takes half the decay budget, ignoring v_k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from coord.controllers.qp.constraints import Barrier, Context, block
from coord.controllers.qp.constraints.barrier import BarrierConfig, barrier_rows
from coord.sim.proximity import Proximity


@dataclass(frozen=True)
class RobotsConfig(BarrierConfig):
    reciprocal: bool = False  # True: half the decay budget each, the neighbour's velocity ignored


@block("robots", RobotsConfig)
class Robots:
    slack = "s"

    def __init__(self, cfg: RobotsConfig) -> None:
        self.cfg = cfg

    def start(self, world) -> None:
        pass

    def rows(self, ctx: Context) -> Barrier:
        world, prox = ctx.world, ctx.prox
        i, k, d, p_i, p_k = nearest_pairs(prox, self.cfg.max_rows)
        n, v_pk = _normals(p_i, p_k, d, k, world.velocities, world.poses)
        return barrier_rows(self.cfg, ctx, i, d, n, p_i, v_pk, self.slack, self.cfg.reciprocal,
                            selected=True)


def nearest_pairs(prox: Proximity, max_rows: int) -> tuple[np.ndarray, ...]:
    """(i, k, d, p_i, p_k) of the `max_rows` nearest robot rows of each robot, every row read
    both ways (`coord.sim.proximity.point_pairs`: i's point against k, then k's nearest point
    against i), grouped by robot, nearest first, ties in `point_pairs` order: the rows that
    `barrier.nearest` selects from `point_pairs`, without building the doubled arrays."""
    v = _select(prox.robot, prox.neighbor, prox.distance, prox.n_robots, max_rows)
    return _gather(v, prox.robot, prox.neighbor, prox.distance, prox.points, prox.point,
                   prox.closest)


@numba.njit(cache=True, nogil=True)
def _normals(p_i, p_k, d, k, vel, poses):  # pragma: no cover
    """n = (p_i - p_k) / max(d, 1e-12) and v_k(p_k) = v_k + omega_k x (p_k - x_k) per row."""
    m = len(d)
    n, v = np.empty((m, 2)), np.empty((m, 2))
    for r in range(m):
        s = max(d[r], 1e-12)
        n[r, 0], n[r, 1] = (p_i[r, 0] - p_k[r, 0]) / s, (p_i[r, 1] - p_k[r, 1]) / s
        j = k[r]
        ox, oy = p_k[r, 0] - poses[j, 0], p_k[r, 1] - poses[j, 1]
        v[r, 0], v[r, 1] = vel[j, 0] + vel[j, 2] * -oy, vel[j, 1] + vel[j, 2] * ox
    return n, v


@numba.njit(cache=True, nogil=True)
def _gather(v, robot, nbr, dist, points, point, closest):  # pragma: no cover
    """(i, k, d, p_i, p_k) of the selected rows v (row j from i's side: j; from k's: -1 - j,
    the two ends swapped)."""
    m = len(v)
    i, k, d = np.empty(m, np.int64), np.empty(m, np.int64), np.empty(m)
    p_i, p_k = np.empty((m, 2)), np.empty((m, 2))
    for r in range(m):
        first = v[r] >= 0
        j = v[r] if first else -1 - v[r]
        own, near = points[point[j]], closest[j]
        i[r], k[r] = (robot[j], nbr[j]) if first else (nbr[j], robot[j])
        d[r] = dist[j]
        a, b = (own, near) if first else (near, own)
        p_i[r, 0], p_i[r, 1], p_k[r, 0], p_k[r, 1] = a[0], a[1], b[0], b[1]
    return i, k, d, p_i, p_k


@numba.njit(cache=True, nogil=True)
def _select(robot, nbr, dist, n, max_rows):  # pragma: no cover
    """The rows (robot row j read from i's side: j; from k's side: -1 - j) of each robot's
    `max_rows` smallest keys robot + d / (max d + 1) (`barrier.nearest`'s stable sort key on
    `point_pairs`), ties in `point_pairs` order, grouped by robot, nearest first."""
    scale = 0.0  # the largest robot row distance, at least 0
    for j in range(len(dist)):
        if nbr[j] < n:
            scale = max(scale, dist[j])
    scale += 1.0
    key = np.empty((n, max_rows))
    idx = np.empty((n, max_rows), np.int64)
    count = np.zeros(n, np.int64)
    for side in range(2):  # point_pairs order: every row from i's side, then from k's
        for j in range(len(dist)):
            if nbr[j] >= n:
                continue  # an obstacle row
            i = robot[j] if side == 0 else nbr[j]
            kv = i + dist[j] / scale
            c = count[i]
            if c == max_rows and kv >= key[i, c - 1]:
                continue  # not among the nearest (a tie keeps the earlier row)
            at = c if c < max_rows else max_rows - 1
            while at > 0 and key[i, at - 1] > kv:
                key[i, at], idx[i, at] = key[i, at - 1], idx[i, at - 1]
                at -= 1
            key[i, at] = kv
            idx[i, at] = j if side == 0 else -1 - j
            if c < max_rows:
                count[i] = c + 1
    out = np.empty(count.sum(), np.int64)
    w = 0
    for i in range(n):
        out[w:w + count[i]] = idx[i, :count[i]]
        w += count[i]
    return out
