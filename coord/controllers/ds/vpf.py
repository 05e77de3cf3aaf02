"""VPF: velocity potential field (paper Sec. II-5, ref. [19]) with VPFM's regulation.

The attraction (1) plus the largest repulsion along the normal (10), regulated by the
sender's distance to its goal (11)(12), fused by the weighted least squares (14)-(18); no
modulation. It is VPFM with the modulation switched off.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from coord.config import option
from coord.controllers.base import register
from coord.controllers.ds.base import CodeOutput, DSController
from coord.controllers.ds.switches import DISTANCE, REPULSION_FROM, Switches


@dataclass(frozen=True)
class VPFConfig(CodeOutput):
    beta: float = 0.01  # eq. (9)(11), as VPFM
    repulsion_from: Literal["largest", "nearest"] = "largest"  # as VPFM (13)
    distance: Literal["buffer", "public_code"] = option("buffer")  # as VPFM

    def check(self):
        if not self.beta > 0:
            yield "beta", f"must be positive, got {self.beta}"
        yield from self.output_problems()

    def switches(self) -> Switches:
        return Switches(modulation=False, beta=self.beta,
                        repulsion_from=REPULSION_FROM[self.repulsion_from],
                        distance=DISTANCE[self.distance])


@register("vpf", VPFConfig)
class VPF(DSController):
    """Attraction plus regulated normal repulsion, per control point, fused rigidly."""
