"""DSM: dynamical-system modulation (Khansari-Zadeh & Billard, the paper's ref. [23]) on the
boundary control points of each robot, as in refs. [24][25] (paper Sec. II-6).

The attraction (1) is modulated around every sensed neighbour (2)-(6), the neighbours combined
as in [23] (a product of modulations whose eigenvalues are weighted so that the nearest
neighbour dominates near its surface), and fused by the weighted least squares (14)-(18); no
repulsion. Neighbours are static obstacles in the modulation by default (M_k f), so a
robot at its target (f = 0) is static and non-reactive, as the paper describes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from coord.controllers.base import register
from coord.controllers.ds.base import CodeModulation, CodeOutput, DSController
from coord.controllers.ds.switches import (
    COMBINE,
    DISTANCE,
    NEIGHBOR_VELOCITY,
    REPULSION,
    Switches,
)


@dataclass(frozen=True)
class DSMConfig(CodeModulation, CodeOutput):
    c_n: float = 1.0  # lambda_n = 1 - c_n / Gamma, ref. [23]
    c_e: float = 1.0  # lambda_e = 1 + c_e / Gamma, ref. [23]
    # [24][25]'s distance function is not given in the paper; our choice is the buffered
    # Gamma (9) of every method (the public code too shares one Gamma); "plain": Gamma = d + 1,
    # the textbook form of [23]; "public_code": the code's, 1 + (d - b) beyond the buffer and
    # 1.001 on and inside it
    distance: Literal["buffer", "plain", "public_code"] = "buffer"
    beta: float = 0.01  # used only with distance = "buffer"
    neighbor_velocity: Literal["none", "full", "approaching_normal", "public_code"] = "none"  # (2)
    combine: Literal["product", "linear", "angle"] = "product"  # [23]'s product of weighted
    # modulations; "linear": VPFM's weighted average (7)(8); "angle": the public code's
    # angle-space weighted sum
    emergency_gamma: float | None = None  # code: 1.01 (about the buffer's edge); None: off.
    # The public code's (GitHub Mikasatlx/VPFM-BioRob-EPFL, its LASA library's "repulsive
    # obstacle") emergency push on a control point with Gamma below this, in the form below
    emergency_push: Literal["public_code", "v_max"] = "v_max"  # "public_code": the code's
    # form, the modulated velocity of each such neighbour replaced by a radial push of
    # 5 ((g_e / Gamma)^5 - g_e) away from its reference point (0.18 m/s on the buffer), before
    # the neighbours are combined; "v_max": a stronger reading, the approach toward the nearest such neighbour
    # removed and v_max along its normal added after the combination

    def check(self):
        if not (self.c_n > 0 and self.c_e > 0):
            yield "c_n", "c_n and c_e must be positive"
        if not self.beta > 0:
            yield "beta", f"must be positive, got {self.beta}"
        yield from self.modulation_problems()
        yield from self.output_problems()
        if self.emergency_gamma is not None and not self.emergency_gamma > 1:
            yield "emergency_gamma", f"must exceed 1, got {self.emergency_gamma}"
        code_push = self.emergency_gamma is not None and self.emergency_push == "public_code"
        if code_push and self.combine == "product":
            yield "emergency_push", "'public_code' needs combine = 'linear' or 'angle'"
        if (code_push and self.modulation_cutoff is not None
                and self.emergency_gamma > self.modulation_cutoff):
            yield "emergency_push", ("'public_code' pushes only where a row modulates: "
                                     "emergency_gamma must not exceed modulation_cutoff")
        pairwise = (self.no_tail_effect or self.radial_basis
                    or self.neighbor_velocity in ("public_code", "approaching_normal"))
        if self.combine == "product" and pairwise:
            yield "combine", ("no_tail_effect, radial_basis and neighbor_velocity = "
                              "'approaching_normal' or 'public_code' need combine = 'linear' "
                              "or 'angle'")

    def switches(self, repulsion: str = "none") -> Switches:
        return Switches(repulsion=REPULSION[repulsion], distance=DISTANCE[self.distance],
                        c_n=self.c_n, c_e=self.c_e, beta=self.beta, **self.modulation_switches(),
                        neighbor_velocity=NEIGHBOR_VELOCITY[self.neighbor_velocity],
                        combine=COMBINE[self.combine],
                        emergency_gamma=self.emergency_gamma or 0.0,
                        emergency_code=self.emergency_push == "public_code")


RETIRED = {"saturate_attraction": "removed: the attraction (1) is not clipped before the "
                                  "modulation"}


@register("dsm", DSMConfig, retired=RETIRED)
class DSM(DSController):
    """Modulated attraction on control points, fused rigidly; static once converged."""
