"""casadi `sqpmethod`: sequential quadratic programming, one QP per iteration solved by a
casadi conic plugin (`qpsol`: hpipm with the NLP's stage structure by default, or qrqp, osqp),
the exact Lagrangian Hessian convexified for the QP; `rti = true` in `solver_options` stops it
after one iteration (the `rti` back-end, `backends/rti.py`, which also takes the full step)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from coord.controllers.cbf_mpc.backends import register
from coord.controllers.cbf_mpc.backends.base import Backend

QP_OPTIONS: dict[str, dict[str, Any]] = {
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False,
             "error_on_fail": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "polish": True,
                      "max_iter": 4000}, "error_on_fail": False, "warm_start_primal": True},
    "hpipm": {"hpipm": {"iter_max": 100, "mode": "robust"}, "error_on_fail": False},
}


@register("sqp")
class Sqp(Backend):
    plugin = "sqpmethod"
    qp_plugins = ("hpipm",)
    defaults: ClassVar[dict[str, Any]] = {
        "print_time": False, "error_on_fail": False, "print_header": False,
        "print_iteration": False, "print_status": False, "qpsol": "hpipm", "max_iter": 50,
        "tol_pr": 1e-6, "tol_du": 1e-4, "convexify_strategy": "regularize",
        "convexify_margin": 1e-6, "hessian_approximation": "exact",
    }
    statuses: ClassVar[dict[str, str]] = {"Solve_Succeeded": "SOLVED"}  # failures: see Backend.classify
    infeasible_violation = 1e-4
    acceptable = ("Search_Direction_Becomes_Too_Small",)  # SOLVED_INACCURATE when feasible
    warm_capable = True
    thread_safe = True  # sqpmethod with qrqp / osqp (one instance per thread)

    def __init__(self, options: dict[str, Any]):
        options = dict(options)
        self.rti = bool(options.pop("rti", False))
        super().__init__(options)
        qp = self.options["qpsol"]
        self.qp_plugins = (qp,)
        merged = dict(QP_OPTIONS.get(qp, {}))
        merged.update(self.options.get("qpsol_options", {}))
        self.options["qpsol_options"] = merged
        if self.rti:
            self.options["max_iter"] = 1

    def solver_options(self, layout: Any, warm: bool) -> dict[str, Any]:
        opts = dict(self.options)
        if opts["qpsol"] == "hpipm":  # the QP's stages: those of the NLP
            qpo = dict(opts["qpsol_options"])
            qpo.update(stage_dims(layout))
            opts["qpsol_options"] = qpo
        return opts

    def max_iter(self) -> int | None:
        return int(self.options["max_iter"])

    def succeeded(self, stats: dict, native: str) -> bool:
        if self.rti:  # one QP step: a success if the QP was solved
            return native in ("Solve_Succeeded", "Maximum_Iterations_Exceeded")
        return bool(stats.get("success", False))


def stage_dims(layout: Any) -> dict[str, Any]:
    """hpipm's N, nx, nu, ng from the NLP's stage layout (states X_k, the rest controls;
    the dynamics rows are the gap-closing ones, every other row a stage constraint)."""
    z_stage, g_stage = layout.layout.z_stage, layout.layout.g_stage
    n = layout.n
    nx = [6] * (n + 1)
    nu = [int(np.sum(z_stage == k)) - 6 for k in range(n + 1)]
    dyn = np.zeros(layout.ng, bool)
    for key, idx in layout.layout.g.items():
        if key[0] == "dyn":
            dyn[idx] = True
    ng = [int(np.sum((g_stage == k) & ~dyn)) for k in range(n + 1)]
    return {"N": n, "nx": nx, "nu": nu, "ng": ng}
