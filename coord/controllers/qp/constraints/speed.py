"""`speed`: the robot's linear speed limit, ||(vx, vy)|| <= v_max.

A second-order cone where the back-end takes cones; else the inscribed regular K-gon
(K = `kgon_sides` of vpfm_qp), rows c_k vx + s_k vy <= v_max cos(pi / K) with
(c_k, s_k) = (cos, sin)(2 pi k / K), k = 0..K-1 (inside the disc: the world never clips).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coord.controllers.qp.constraints import Context, Fixed, block


@dataclass(frozen=True)
class SpeedConfig:
    pass


@block("speed", SpeedConfig)
class Speed:
    slack = None

    def __init__(self, cfg: SpeedConfig) -> None:
        self.cfg = cfg
        self._cache: dict = {}

    def start(self, world) -> None:
        self._cache = {}

    def bounds(self, world):
        return world.v_max, None

    def rows(self, ctx: Context) -> Fixed:
        import solvers
        from solvers.stack import SharedCones

        world, lay, nv = ctx.world, ctx.layout, ctx.n_vars
        key = (ctx.cone, nv, ctx.kgon_sides)
        if key not in self._cache:
            cols = (lay["vx"], lay["vy"])
            if ctx.cone:  # robot i: SOC(cols, v_max[i])
                out = Fixed(np.zeros((world.n, 0, nv)), np.zeros((world.n, 0)),
                            np.zeros((world.n, 0)),
                            SharedCones((cols,), np.array(world.v_max, float).reshape(-1, 1)))
            else:
                kg = [solvers.inscribed_kgon_rows(cols, float(v), ctx.kgon_sides, nv)
                      for v in world.v_max]
                out = Fixed(np.stack([k[0] for k in kg]), np.stack([k[1] for k in kg]),
                            np.stack([k[2] for k in kg]))
            self._cache[key] = out
        return self._cache[key]
