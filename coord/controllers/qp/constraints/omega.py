"""`omega`: the robot's angular speed limit, -omega_max <= omega <= omega_max (one row)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coord.controllers.qp.constraints import Context, Fixed, block


@dataclass(frozen=True)
class OmegaConfig:
    pass


@block("omega", OmegaConfig)
class Omega:
    slack = None

    def __init__(self, cfg: OmegaConfig) -> None:
        self.cfg = cfg
        self._cache: dict = {}

    def start(self, world) -> None:
        self._cache = {}

    def bounds(self, world):
        return None, world.omega_max

    def rows(self, ctx: Context) -> Fixed:
        nv = ctx.n_vars
        if nv not in self._cache:
            n = ctx.world.n
            self._cache[nv] = Fixed(
                np.broadcast_to(np.eye(nv)[ctx.layout["omega"]], (n, 1, nv)),
                -ctx.world.omega_max[:, None], ctx.world.omega_max[:, None])
        return self._cache[nv]
