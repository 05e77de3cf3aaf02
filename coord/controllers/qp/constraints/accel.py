"""`accel`: the world's acceleration limits, so that the executed command is the QP's.

With v_0 = (vx, vy)_0 and omega_0 the robot's current velocity (`World.velocities`),
dv = accel_max dt and dw = alpha_max dt (`World.accel_max`, `alpha_max`):

    ||(vx, vy) - v_0|| <= dv   as the inscribed K-gon (K = vpfm_qp's `kgon_sides`):
        c_k vx + s_k vy <= dv cos(pi / K) + c_k v_0x + s_k v_0y,  k = 0..K-1,
    omega_0 - dw <= omega <= omega_0 + dw.

The disc is always a K-gon (the back-ends' cones are centred at 0, this one is not); being
inside the disc, the world's limit never changes the command. A limit the world does not
have (inf) gives no rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coord.controllers.qp.constraints import Context, Fixed, block


@dataclass(frozen=True)
class AccelConfig:
    pass


@block("accel", AccelConfig)
class Accel:
    slack = None

    def __init__(self, cfg: AccelConfig) -> None:
        self.cfg = cfg

    def start(self, world) -> None:
        pass

    def rows(self, ctx: Context) -> Fixed:
        world, lay, nv, n = ctx.world, ctx.layout, ctx.n_vars, ctx.world.n
        v0 = world.velocities
        parts_a, parts_lo, parts_hi = [], [], []
        if math.isfinite(world.accel_max):
            k = ctx.kgon_sides
            t = 2.0 * math.pi * np.arange(k) / k
            g = np.zeros((k, nv))
            g[:, lay["vx"]], g[:, lay["vy"]] = np.cos(t), np.sin(t)
            reach = world.accel_max * world.dt * math.cos(math.pi / k)
            parts_a.append(np.broadcast_to(g, (n, k, nv)))
            parts_lo.append(np.full((n, k), -np.inf))
            parts_hi.append(reach + v0[:, :2] @ g[:, [lay["vx"], lay["vy"]]].T)
        if math.isfinite(world.alpha_max):
            dw = world.alpha_max * world.dt
            parts_a.append(np.broadcast_to(np.eye(nv)[lay["omega"]], (n, 1, nv)))
            parts_lo.append(v0[:, 2:3] - dw)
            parts_hi.append(v0[:, 2:3] + dw)
        if not parts_a:
            return Fixed(np.zeros((n, 0, nv)), np.zeros((n, 0)), np.zeros((n, 0)))
        return Fixed(np.concatenate(parts_a, 1), np.concatenate(parts_lo, 1),
                     np.concatenate(parts_hi, 1))
