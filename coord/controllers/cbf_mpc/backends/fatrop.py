"""FATROP (casadi plugin `fatrop`): an interior-point method whose linear algebra is a Riccati
recursion over the NLP's stages (x_k, u_k), found by its structure detection."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from coord.controllers.cbf_mpc.backends import register
from coord.controllers.cbf_mpc.backends.base import Backend


@register("fatrop")
class Fatrop(Backend):
    plugin = "fatrop"
    defaults: ClassVar[dict[str, Any]] = {
        "print_time": False, "error_on_fail": False, "structure_detection": "auto",
        "fatrop": {"print_level": 0, "max_iter": 100, "tolerance": 1e-4,
                   "tol_acceptable": 1e-3, "acceptable_iter": 5},
    }
    statuses: ClassVar[dict[str, str]] = {"0": "SOLVED"}  # fatrop's return flag: 0 converged, else failed (see classify)
    infeasible_violation = 1e-4

    def solver_options(self, layout: Any, warm: bool) -> dict[str, Any]:
        opts = dict(self.options)
        if opts.get("structure_detection") == "auto":
            opts["equality"] = [bool(e) for e in layout.equality]
        return opts

    def max_iter(self) -> int | None:
        return int(self.options.get("fatrop", {}).get("max_iter", 1000))

    def prepare(self, args: dict[str, np.ndarray], layout: Any) -> dict[str, np.ndarray]:
        """Rows flagged as equalities must be equalities in every call: an inactive slot's
        equality rows (free there, their duals fixed at 0, so the row is 0) become 0 = 0."""
        free = layout.equality & np.isinf(args["lbg"])
        args = dict(args, lbg=np.where(free, 0.0, args["lbg"]),
                    ubg=np.where(free, 0.0, args["ubg"]))
        # variables fixed at 0 (inactive or padding duals) stall an interior point that keeps
        # them as two-sided bounds: they get [0, inf) instead; with their rows free (and the
        # padding's offsets positive) the w_dual regularization takes them to 0
        fixed = (args["lbx"] == 0.0) & (args["ubx"] == 0.0)
        args["ubx"] = np.where(fixed, np.inf, args["ubx"])
        return args
