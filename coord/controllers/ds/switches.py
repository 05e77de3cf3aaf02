"""The switches of the DS kernel (`coord.controllers.ds.kernel`): which variant of each of its
pieces runs. The defaults are VPFM as the paper writes it; each method's config states only
where it differs."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# how a control point combines the attraction modulated by each neighbour
COMBINE_LINEAR, COMBINE_ANGLE, COMBINE_PRODUCT = 0, 1, 2  # product: M = prod_k M_k(w_k), ref. [23]
COMBINE = {"linear": COMBINE_LINEAR, "angle": COMBINE_ANGLE, "product": COMBINE_PRODUCT}
# which neighbour's repulsion a control point takes
FROM_LARGEST, FROM_NEAREST = 0, 1
REPULSION_FROM = {"largest": FROM_LARGEST, "nearest": FROM_NEAREST}
# what part of the neighbour's point velocity enters (2); "none" treats neighbours as static;
# "public_code": the code's one velocity per point shared by all neighbours (`combinations.code_velocity`)
NBR_FULL, NBR_APPROACHING_NORMAL, NBR_NONE, NBR_CODE = 0, 1, 2, 3
NEIGHBOR_VELOCITY = {"full": NBR_FULL, "approaching_normal": NBR_APPROACHING_NORMAL,
                     "none": NBR_NONE, "public_code": NBR_CODE}
# the distance function Gamma_k(d)
DIST_BUFFER, DIST_PLAIN, DIST_CODE = 0, 1, 2
DISTANCE = {"buffer": DIST_BUFFER, "plain": DIST_PLAIN, "public_code": DIST_CODE}
# the repulsive term added to the attraction (13); "code_safety": the public code's Safe-HDSM
REP_NONE, REP_REGULATED, REP_SAFETY, REP_CODE_SAFETY = 0, 1, 2, 3
REPULSION = {"none": REP_NONE, "regulated": REP_REGULATED, "safety": REP_SAFETY,
             "code_safety": REP_CODE_SAFETY}


class Switches(NamedTuple):
    """Numeric switches of the kernel, passed to it as one tuple."""

    modulation: bool = True   # modulate the attraction (2)-(8)
    repulsion: int = REP_REGULATED  # REPULSION: none, VPFM's (10)-(12), Safe-HDSM's safety
    distance: int = DIST_BUFFER     # DISTANCE: buffered (9), plain d + 1 or the code's
    c_n: float = 1.0
    c_e: float = 1.0
    beta: float = 0.01
    no_tail_effect: bool = False   # lambda_n = 1 where the point moves away from the neighbour
    modulation_cutoff: float = np.inf  # modulate only from rows with Gamma < cutoff
    radial_basis: bool = False     # E = [radial direction from x_k,ref, surface tangent]
    neighbor_velocity: int = NBR_FULL   # NEIGHBOR_VELOCITY
    combine: int = COMBINE_LINEAR       # COMBINE
    repulsion_from: int = FROM_LARGEST  # REPULSION_FROM
    gamma_crit_near: float = 1.1  # Safe-HDSM critical Gamma near the goal
    gamma_crit_far: float = 1.3  # ... and far from it
    emergency_gamma: float = 0.0  # > 1: a point with Gamma below it gets DSM's emergency push
    emergency_code: bool = False  # the push's form: the public code's (replaces the row's
    # modulated velocity by a radial push) or ours (v_max along n added after the combination)
