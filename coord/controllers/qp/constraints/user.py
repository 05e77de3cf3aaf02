"""`user`: a discrete-time barrier row per control point near the moving user (a disc).

For control point p of robot i (reference x_i) at distance d = |p - c| - radius from the
user's circle, n the unit normal from the circle's nearest point q toward p and v_u(q) the
user's velocity there (known to every robot that senses it, paper Sec. IV-B4):

    n . (v + omega x (p - x_i)) + s >= n . v_u(q) - alpha (d - d_safe) / dt,

the `max_rows` nearest per robot, from the proximity rows of obstacle j = len(walls) and,
per robot, its exact nearest point pair with the disc (`user_pairs`: a disc can touch an edge
between two control points, where no control-point row sees it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coord.controllers.qp.constraints import Barrier, Context, block
from coord.controllers.qp.constraints.barrier import BarrierConfig, barrier_rows, obstacle_rows
from coord.sim.proximity import obstacle_point_velocity, user_pairs


@dataclass(frozen=True)
class UserConfig(BarrierConfig):
    pass


@block("user", UserConfig)
class User:
    slack = "s"

    def __init__(self, cfg: UserConfig) -> None:
        self.cfg = cfg

    def start(self, world) -> None:
        pass

    def rows(self, ctx: Context) -> Barrier:
        world, prox = ctx.world, ctx.prox
        j_user = len(world.walls)
        if world.user is None or not hasattr(prox, "n_robots"):
            i, d, n, p = (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 2)),
                          np.zeros((0, 2)))
            v = np.zeros((0, 2))
        else:
            i, d, n, p, _ = obstacle_rows(prox, prox.n_robots, lambda j: j == j_user)
            u_i, u_d, u_p, _, u_n = user_pairs(world)
            i, d, n, p = np.r_[i, u_i], np.r_[d, u_d], np.vstack([n, u_n]), np.vstack([p, u_p])
            closest = p - (d[:, None] * n)
            v = obstacle_point_velocity(world, j_user, closest)
        return barrier_rows(self.cfg, ctx, i, d, n, p, v, self.slack)
