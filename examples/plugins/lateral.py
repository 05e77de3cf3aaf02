"""A QP block plugin, `lateral`: the body-frame sideways speed of every robot's command,
|-sin(phi) vx + cos(phi) vy| <= v_side, as one row per robot over the named variables.

`lateral.toml` beside this file names it in VPFM-QP's `constraints`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import coord
from coord.controllers.qp.constraints import Context, Fixed


@dataclass(frozen=True)
class LateralConfig:
    v_side: float = 0.1  # largest sideways speed [m/s]


@coord.register_block("lateral", LateralConfig)
class Lateral:
    slack = None  # or a slack's name ("s": shared with the barrier blocks)

    def __init__(self, cfg: LateralConfig) -> None:
        self.cfg = cfg

    def start(self, world) -> None:
        pass

    def rows(self, ctx: Context) -> Fixed:
        n, phi = ctx.world.n, ctx.world.poses[:, 2]
        a = np.zeros((n, 1, ctx.n_vars))
        a[:, 0, ctx.layout["vx"]] = -np.sin(phi)
        a[:, 0, ctx.layout["vy"]] = np.cos(phi)
        v = np.full((n, 1), self.cfg.v_side)
        return Fixed(a, -v, v)
