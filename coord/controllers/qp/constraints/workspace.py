"""`workspace`: every control point stays inside the room's rectangle, where it has one.

For control point p = (p_x, p_y) of robot i, r = p - x_i, its velocity v + omega x r =
(vx - omega r_y, vy + omega r_x), and the rectangle [x_min, x_max] x [y_min, y_max]
(`World.workspace`), one barrier row per side whose distance h = (signed gap) - d_safe:

    (vx - omega r_y)  + s >= -alpha (p_x - x_min - d_safe) / dt
   -(vx - omega r_y)  + s >= -alpha (x_max - p_x - d_safe) / dt
    (vy + omega r_x)  + s >= -alpha (p_y - y_min - d_safe) / dt
   -(vy + omega r_x)  + s >= -alpha (y_max - p_y - d_safe) / dt,

the `max_rows` nearest (smallest gap) per robot. No rows without a workspace.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coord.controllers.qp.constraints import Barrier, Context, block
from coord.controllers.qp.constraints.barrier import BarrierConfig, barrier_rows

_SIDES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])  # inward normals


@dataclass(frozen=True)
class WorkspaceConfig(BarrierConfig):
    pass


@block("workspace", WorkspaceConfig)
class Workspace:
    slack = "s"

    def __init__(self, cfg: WorkspaceConfig) -> None:
        self.cfg = cfg

    def start(self, world) -> None:
        pass

    def rows(self, ctx: Context) -> Barrier:
        world = ctx.world
        if world.workspace is None:
            z = np.zeros(0)
            return barrier_rows(self.cfg, ctx, z.astype(np.int64), z, np.zeros((0, 2)),
                                np.zeros((0, 2)), np.zeros((0, 2)), self.slack)
        x_min, x_max, y_min, y_max = world.workspace
        pts = world.control_world()
        gaps = np.stack([pts[:, 0] - x_min, x_max - pts[:, 0], pts[:, 1] - y_min,
                         y_max - pts[:, 1]], 1)  # (P, 4) distance to each side
        n_sides = len(_SIDES)
        i = np.repeat(world.control_owner, n_sides)
        p = np.repeat(pts, n_sides, axis=0)
        n = np.tile(_SIDES, (len(pts), 1))
        return barrier_rows(self.cfg, ctx, i, gaps.reshape(-1), n, p,
                            np.zeros((len(i), 2)), self.slack)
