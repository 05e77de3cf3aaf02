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

import numpy as np

from coord.controllers.base import register
from coord.controllers.ds import DSController
from coord.ds_kernel import (
    COMBINE,
    NEIGHBOR_VELOCITY,
    REPULSION,
    REPULSION_FROM,
    Switches,
)
from coord.world import World, limit_speed


@dataclass(frozen=True)
class VPFMConfig:
    """VPFM parameters. Defaults are the paper's; the `code_*`-style options reproduce
    departures of the paper's public code and are off by default."""

    c_n: float = 1.0  # normal modulation strength, eq. (6) (paper: 1)
    c_e: float = 1.0  # tangent modulation strength, eq. (6) (paper: 1)
    beta: float = 0.01  # eq. (9)(11); the paper says only "small, -> 0+": our choice
    repulsion: bool = True  # eq. (10)-(13); False leaves the modulated attraction only
    # --- departures of the paper's public code (FACTS.md), each off by default ---
    no_tail_effect: bool = False  # lambda_n = 1 where the point moves away from R_k
    modulation_cutoff: float | None = None  # code: 1.5, modulate only from R_k with Gamma < it
    radial_basis: bool = False  # code: E = [radial direction from x_k,ref to x, surface tangent]
    # code ("code"): one neighbour velocity per point, weighted over the modulating neighbours,
    # 1.3 e^-(Gamma-1) x the approaching normal part of the linear velocity plus e^-(Gamma-1) x
    # the rotational part; "approaching_normal": each neighbour's point velocity's normal part
    neighbor_velocity: Literal["full", "approaching_normal", "code"] = "full"
    combine: Literal["linear", "angle"] = "linear"  # code: angle-space weighted sum, not (7)
    repulsion_from: Literal["largest", "nearest"] = "largest"  # code: the nearest object only
    code_output_filter: bool = False  # code: clip to 0.6 m/s, 1.5 rad/s, then 0.75 low-pass
    stop_when_converged: bool = False  # code: converged robots on which no repulsion acts
    # (no control point in a neighbour's repulsion range (11)) commanded to zero

    def check(self):
        if not (self.c_n > 0 and self.c_e > 0):
            yield "c_n", "c_n and c_e must be positive"
        if not self.beta > 0:
            yield "beta", f"must be positive, got {self.beta}"
        if self.modulation_cutoff is not None and not self.modulation_cutoff > 1:
            yield "modulation_cutoff", f"must exceed 1, got {self.modulation_cutoff}"

    def switches(self) -> Switches:
        """The kernel switches for these settings (modulation and repulsion on)."""
        return Switches(
            repulsion=REPULSION["regulated" if self.repulsion else "none"],
            c_n=self.c_n, c_e=self.c_e, beta=self.beta, no_tail_effect=self.no_tail_effect,
            modulation_cutoff=np.inf if self.modulation_cutoff is None else self.modulation_cutoff,
            radial_basis=self.radial_basis,
            neighbor_velocity=NEIGHBOR_VELOCITY[self.neighbor_velocity],
            combine=COMBINE[self.combine], repulsion_from=REPULSION_FROM[self.repulsion_from])


@register("vpfm", VPFMConfig)
class VPFM(DSController):
    """The paper's controller, batched over all robots (each uses only what it senses)."""

    def finish(self, world: World, xi: np.ndarray) -> np.ndarray:
        """The public code's output stage, when asked for; identity by default. Its low-pass
        filter blends with the robots' current velocities, as the public code does."""
        if self.cfg.code_output_filter:
            xi = limit_speed(xi, np.full(world.n, 0.6), np.full(world.n, 1.5))
            xi = 0.75 * xi + 0.25 * world.velocities
        if self.cfg.stop_when_converged:  # as the code: only while no repulsion acts on it
            xi = np.where((world.converged() & ~self.repelled)[:, None], 0.0, xi)
        return xi
