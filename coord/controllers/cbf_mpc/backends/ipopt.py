"""IPOPT (casadi's bundled build, MUMPS): the reference NLP back-end."""

from __future__ import annotations

from typing import Any, ClassVar

from coord.controllers.cbf_mpc.backends import register
from coord.controllers.cbf_mpc.backends.base import Backend

# IPOPT's warm start from the previous multipliers (the controller's `warm_start`)
WARM: dict[str, Any] = {
    "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.mu_init": 1e-4,
}


@register("ipopt")
class Ipopt(Backend):
    plugin = "ipopt"
    defaults: ClassVar[dict[str, Any]] = {
        "print_time": False, "error_on_fail": False,
        "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.linear_solver": "mumps",
        "ipopt.max_iter": 100, "ipopt.tol": 1e-4, "ipopt.acceptable_tol": 1e-3,
        "ipopt.acceptable_constr_viol_tol": 1e-4, "ipopt.acceptable_iter": 5,
    }
    statuses: ClassVar[dict[str, str]] = {
        "Solve_Succeeded": "SOLVED", "Solved_To_Acceptable_Level": "SOLVED_INACCURATE",
        "Infeasible_Problem_Detected": "PRIMAL_INFEASIBLE",
        "Maximum_Iterations_Exceeded": "MAX_ITER", "Maximum_CpuTime_Exceeded": "TIME_LIMIT",
        "Maximum_WallTime_Exceeded": "TIME_LIMIT", "Invalid_Option": "UNSUPPORTED",
        "Diverging_Iterates": "NUMERICAL_ERROR", "Restoration_Failed": "NUMERICAL_ERROR",
        "Error_In_Step_Computation": "NUMERICAL_ERROR",
        "Search_Direction_Becomes_Too_Small": "NUMERICAL_ERROR",
        "Invalid_Number_Detected": "NUMERICAL_ERROR",
        "Not_Enough_Degrees_Of_Freedom": "INVALID_PROBLEM",
    }
    warm_capable = True

    def solver_options(self, layout: Any, warm: bool) -> dict[str, Any]:
        opts = dict(self.options)
        if warm:
            opts.update(WARM)
            opts["ipopt.max_iter"] = min(layout.cfg.warm_max_iter, opts.get("ipopt.max_iter", 3000))
        return opts
