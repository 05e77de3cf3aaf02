"""VPFM: velocity potential field modulation (Tang et al.), equations (1)-(18) as written.

Per control point x of robot R_i: attraction (1), modulated by every sensed neighbour R_k (2)-(6)
with the buffered distance function (9), averaged with the dynamic weights (7)(8); plus the
largest repulsion (10) whose range and strength are regulated by R_k's distance to its own
target (11)(12); summed (13); fused into one rigid-body velocity by weighted least squares
(14)-(18); linear speed scaled back to v_max and |omega| clipped to the robot's omega_max.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from coord.config import option
from coord.controllers.base import register
from coord.controllers.ds.base import CodeModulation, CodeOutput, DSController
from coord.controllers.ds.switches import (
    COMBINE,
    DISTANCE,
    NEIGHBOR_VELOCITY,
    REPULSION,
    REPULSION_FROM,
    Switches,
)


@dataclass(frozen=True)
class VPFMConfig(CodeModulation, CodeOutput):
    """VPFM parameters. Defaults are the paper's; the public code's departures (here and in
    `CodeModulation`, `CodeOutput`) are off by default."""

    c_n: float = 1.0  # normal modulation strength, eq. (6) (paper: 1)
    c_e: float = 1.0  # tangent modulation strength, eq. (6) (paper: 1)
    beta: float = 0.01  # eq. (9)(11); the paper says only "small, -> 0+": our choice
    repulsion: bool = True  # eq. (10)-(13); False leaves the modulated attraction only
    # --- departures of the paper's public code (GitHub Mikasatlx/VPFM-BioRob-EPFL) from the
    # paper, each off by default ---
    # "public_code": one neighbour velocity per point, weighted over the modulating neighbours,
    # 1.3 e^-(Gamma-1) x the approaching normal part of the linear velocity plus e^-(Gamma-1) x
    # the rotational part; "approaching_normal": each neighbour's point velocity's normal part
    neighbor_velocity: Literal["full", "approaching_normal", "public_code"] = "full"
    combine: Literal["linear", "angle"] = "linear"  # code: angle-space weighted sum, not (7)
    repulsion_from: Literal["largest", "nearest"] = "largest"  # code: the nearest object only
    # code: its Gamma, 1 + (d - b) beyond the buffer and 1.001 on and inside it, not (9)
    distance: Literal["buffer", "public_code"] = option("buffer")

    def check(self):
        if not (self.c_n > 0 and self.c_e > 0):
            yield "c_n", "c_n and c_e must be positive"
        if not self.beta > 0:
            yield "beta", f"must be positive, got {self.beta}"
        yield from self.modulation_problems()
        yield from self.output_problems()

    def switches(self) -> Switches:
        """The kernel switches for these settings (modulation and repulsion on)."""
        return Switches(
            repulsion=REPULSION["regulated" if self.repulsion else "none"],
            c_n=self.c_n, c_e=self.c_e, beta=self.beta, **self.modulation_switches(),
            neighbor_velocity=NEIGHBOR_VELOCITY[self.neighbor_velocity],
            combine=COMBINE[self.combine], repulsion_from=REPULSION_FROM[self.repulsion_from],
            distance=DISTANCE[self.distance])


@register("vpfm", VPFMConfig)
class VPFM(DSController):
    """The paper's controller, batched over all robots (each uses only what it senses)."""
