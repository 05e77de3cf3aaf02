"""The real-time iteration (RTI): per control step one SQP iteration, i.e. one QP (hpipm, the
NLP's stage structure), taken in full from the previous solution shifted by one step.

As fast-MPC practice does, it does not iterate to convergence: its first control is that of
one Newton-type step from the shifted plan. The controller starts each solve from the shifted
primal guess with zero multipliers (`warm_start = false`, the default), so the QP's Hessian is
the cost's (constraint curvature ignored, as in a Gauss-Newton step for the least-squares
tracking cost), regularized to be positive definite. hpipm runs in its "speed" mode (on 100
recorded Table I r = 0.9 NLPs 3-5x faster than its "robust" mode, the same first controls).
A QP that fails is a failed solve: the
robot falls back as `fallback` says. How far its first control lies from a converged solve of
the same NLP: `coord profile --controller cbf_mpc` (row `rti`)."""

from __future__ import annotations

from typing import Any

from coord.controllers.cbf_mpc.backends import register
from coord.controllers.cbf_mpc.backends.sqp import Sqp


@register("rti")
class Rti(Sqp):
    def __init__(self, options: dict[str, Any]):
        options = {"max_iter_ls": 0, **options, "rti": True}  # the full step
        if options.get("qpsol", "hpipm") == "hpipm":
            options.setdefault("qpsol_options", {"hpipm": {"iter_max": 50, "mode": "speed"}})
        super().__init__(options)
