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

import numpy as np

from coord.controllers.qp.constraints import Barrier, Context, block
from coord.controllers.qp.constraints.barrier import BarrierConfig, barrier_rows, nearest
from coord.sim.proximity import point_pairs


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
        n_robots = getattr(prox, "n_robots", world.n)
        i, k, d, p_i, p_k = point_pairs(prox)
        robot = (k < n_robots) & (i < n_robots)  # robot pairs (obstacles: walls, user blocks)
        if not robot.all():
            i, k, d, p_i, p_k = i[robot], k[robot], d[robot], p_i[robot], p_k[robot]
        keep = nearest(i, d, world.n, self.cfg.max_rows)  # the rows' math on these only
        i, k, d, p_i, p_k = i[keep], k[keep], d[keep], p_i[keep], p_k[keep]
        v_k, p_ref = world.velocities[k], world.poses[k, :2]
        n = (p_i - p_k) / np.maximum(d, 1e-12)[:, None]
        v_pk = v_k[:, :2] + v_k[:, 2:3] * np.stack([-(p_k - p_ref)[:, 1],
                                                     (p_k - p_ref)[:, 0]], 1)
        return barrier_rows(self.cfg, ctx, i, d, n, p_i, v_pk, self.slack, self.cfg.reciprocal,
                            selected=True)
