"""Safe-HDSM: DSM plus a repulsive safety velocity (the furniture-swarm work, the paper's
ref. [25]; paper Sec. II-6).

On top of DSM's modulated attraction, a control point that moves toward a neighbour inside
the critical range Gamma < Gamma_crit gets a repulsion along the normal with gain
1 / ((Gamma_crit - 1)(Gamma - 1)) times its approach speed (our reading of the gain). Gamma_crit
lies in [1.1, 1.3], regulated on the receiving side by the robot's own distance to its goal.
There is no attractor-repulsor coupling: a converged robot does not move, so it gets no
safety velocity and stays non-reactive.

`safety = "public_code"` is the paper's public code's version instead: from the nearest neighbour
only, whether approaching or not, gain 0.3 / ((range - 1)(Gamma - 1)) inside a range of
Gamma < r_sen + 1 that shrinks to 1 as the receiving robot nears its goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from coord.controllers.base import register
from coord.controllers.ds.base import DSController
from coord.controllers.ds.dsm import RETIRED, DSMConfig
from coord.controllers.ds.switches import Switches


@dataclass(frozen=True)
class SafeHDSMConfig(DSMConfig):
    gamma_crit_near: float = 1.1  # critical Gamma within the buffer of the robot's goal ([25])
    gamma_crit_far: float = 1.3  # ... beyond its sensing radius ([25]); linear in between
    # code: the paper's public code's safety module (its own range; gamma_crit_* then unused)
    safety: Literal["ref25", "public_code"] = "ref25"

    def check(self):
        yield from super().check()
        if not 1.0 < self.gamma_crit_near <= self.gamma_crit_far:
            yield "gamma_crit_near", "need 1 < gamma_crit_near <= gamma_crit_far"

    def switches(self, repulsion: str = "safety") -> Switches:
        if self.safety == "public_code":  # the chosen module
            repulsion = "code_safety"
        return super().switches(repulsion)._replace(gamma_crit_near=self.gamma_crit_near,
                                                    gamma_crit_far=self.gamma_crit_far)


@register("safe_hdsm", SafeHDSMConfig, retired=RETIRED)
class SafeHDSM(DSController):
    """DSM with a safety reflex against approaching neighbours."""
