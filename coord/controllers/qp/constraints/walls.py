"""`walls`: a discrete-time barrier row per control point near a static wall.

For control point p of robot i (reference x_i) at distance d from wall j's boundary, with n
the unit normal from the wall's nearest point toward p (walls are static, v_j = 0):

    n . (v + omega x (p - x_i)) + s >= -alpha (d - d_safe) / dt,

the `max_rows` nearest per robot. The rows are the proximity rows of obstacles j < len(walls)
(`Proximity` rows with neighbor >= n_robots). Where the proximity rows carry no obstacles (a
`Proximity` without `n_robots`), each robot's nearest points to each wall come from the FCL
distance service instead, one row per (robot, wall).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coord.controllers.qp.constraints import Barrier, Context, block
from coord.controllers.qp.constraints.barrier import BarrierConfig, barrier_rows, obstacle_rows
from coord.sim.collision import CollisionWorld


@dataclass(frozen=True)
class WallsConfig(BarrierConfig):
    pass


@block("walls", WallsConfig)
class Walls:
    slack = "s"

    def __init__(self, cfg: WallsConfig) -> None:
        self.cfg = cfg
        self.collisions: CollisionWorld | None = None

    def start(self, world) -> None:
        self.collisions = None

    def rows(self, ctx: Context) -> Barrier:
        world, prox = ctx.world, ctx.prox
        n_walls = len(world.walls)
        if n_walls and hasattr(prox, "n_robots"):
            i, d, n, p, _ = obstacle_rows(prox, prox.n_robots, lambda j: j < n_walls)
        elif n_walls:
            i, d, n, p = self._fcl_rows(world)
        else:
            i, d, n, p = (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 2)),
                          np.zeros((0, 2)))
        return barrier_rows(self.cfg, ctx, i, d, n, p, np.zeros((len(d), 2)), self.slack)

    def _fcl_rows(self, world):
        if self.collisions is None:
            self.collisions = CollisionWorld(world.polygons, walls=world.walls)
        self.collisions.set_poses(world.poses)
        got = [(r, *self.collisions.wall_distance(r, w)) for r in range(world.n)
               for w in range(len(world.walls))]
        i = np.array([g[0] for g in got], np.int64)
        d = np.array([g[1] for g in got], float)
        p_i = np.array([g[2] for g in got], float).reshape(-1, 2)
        p_w = np.array([g[3] for g in got], float).reshape(-1, 2)
        n = (p_i - p_w) / np.maximum(d, 1e-12)[:, None]
        return i, d, n, p_i
