"""Tiny QP framework: one problem type, many back-ends, uniform statuses and timings.

Independent of ``coord``. Solver libraries are imported lazily by the back-end that needs
them, so importing this package is cheap::

    from solvers import QP, make_solver
    sol = make_solver("osqp", "realtime").solve(QP(P, q, A, l, u))
    if sol.status.ok: use(sol.x)

Back-ends: ``available()``. Objective convention: ``0.5 x'Px + q'x`` (see ``solvers.base``).
"""

from solvers.base import QP, SOC, Settings, Solution, Solver, SolverBase, SolverInputError, Status
from solvers.kkt import kkt_residuals, objective
from solvers.polygon import (
    circumscribed_gap,
    circumscribed_kgon_rows,
    inscribed_kgon_rows,
    replace_cones,
)
from solvers.profile import summarize
from solvers.registry import (
    DuplicateSolverError,
    UnknownSolverError,
    available,
    make_solver,
    register,
)
from solvers.transform import (
    diagonal,
    restore_solution,
    restore_x,
    transform_arrays,
    transform_qp,
    whitening,
)

__all__ = [
    "QP",
    "SOC",
    "DuplicateSolverError",
    "Settings",
    "Solution",
    "Solver",
    "SolverBase",
    "SolverInputError",
    "Status",
    "UnknownSolverError",
    "available",
    "circumscribed_gap",
    "circumscribed_kgon_rows",
    "diagonal",
    "inscribed_kgon_rows",
    "kkt_residuals",
    "make_solver",
    "objective",
    "register",
    "replace_cones",
    "restore_solution",
    "restore_x",
    "summarize",
    "transform_arrays",
    "transform_qp",
    "whitening",
]
