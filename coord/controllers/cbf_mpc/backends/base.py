"""What every CBF-MPC NLP back-end provides (see the package docstring)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np


@dataclass
class Outcome:
    """One solve: success, the shared status name, the native status, iterations, the
    solution (x, lam_x, lam_g as flat arrays; None after an exception) and the wall time."""

    ok: bool
    status: str
    native: str
    iterations: int
    x: np.ndarray | None
    lam_x: np.ndarray | None
    lam_g: np.ndarray | None
    solve_s: float


def jit_options() -> dict[str, Any]:
    """casadi options compiling the NLP's functions to C with the system compiler; none (and
    one warning) where no C compiler is found: the interpreted functions are kept."""
    import shutil
    import warnings
    cc = next((c for c in ("gcc", "cc", "clang") if shutil.which(c)), None)
    if cc is None:
        warnings.warn("cbf_mpc jit: no C compiler (gcc, cc, clang) found; using the "
                      "interpreted NLP functions", RuntimeWarning, stacklevel=3)
        return {}
    return {"jit": True, "compiler": "shell",
            "jit_options": {"compiler": cc, "flags": ["-O1"], "verbose": False}}


class Backend:
    """Base class: `build` the casadi solver of an NLP once, then `solve` it many times.

    Subclasses set `plugin` (the casadi nlpsol plugin), `qp_plugins` (conic plugins it needs),
    `defaults` (native options) and `statuses` (native return status -> shared status);
    `warm_capable` says whether `solve` uses the previous multipliers (lam_x0, lam_g0)."""

    name: ClassVar[str] = ""
    plugin: ClassVar[str] = ""
    qp_plugins: ClassVar[tuple[str, ...]] = ()
    defaults: ClassVar[dict[str, Any]] = {}
    statuses: ClassVar[dict[str, str]] = {}
    warm_capable: ClassVar[bool] = False
    # for solvers whose native status does not say why they failed: a failure whose last
    # iterate violates the rows by more than this is reported PRIMAL_INFEASIBLE (`classify`)
    infeasible_violation: ClassVar[float | None] = None
    acceptable: ClassVar[tuple[str, ...]] = ()  # native failures accepted at a feasible iterate
    thread_safe: ClassVar[bool] = False  # may one instance per thread run in parallel

    def __init__(self, options: dict[str, Any]):
        self.options = {**self.defaults, **options}

    @classmethod
    def plugins(cls) -> tuple[str, ...]:
        return (cls.plugin, *cls.qp_plugins)

    @classmethod
    def installed(cls) -> bool:
        import casadi as ca
        try:
            return ca.has_nlpsol(cls.plugin) and all(ca.has_conic(q) for q in cls.qp_plugins)
        except Exception:  # noqa: BLE001  (a plugin that fails to load is not installed)
            return False

    def build(self, name: str, nlp: dict, layout: Any, warm: bool = False):
        """The casadi solver Function of `nlp` (an SX dict x, f, g, p); `layout` is the
        problem's index layout (stage structure, equality rows) for back-ends that need it."""
        import casadi as ca
        opts = self.solver_options(layout, warm)
        if getattr(layout.cfg, "jit", False):
            opts.update(jit_options())
        return ca.nlpsol(name, self.plugin, nlp, opts)

    def solver_options(self, layout: Any, warm: bool) -> dict[str, Any]:
        return dict(self.options)

    def prepare(self, args: dict[str, np.ndarray], layout: Any) -> dict[str, np.ndarray]:
        """The solver's arguments from the controller's (a hook for back-end conventions)."""
        return args

    def native_status(self, stats: dict) -> str:
        return str(stats.get("return_status"))

    def violation(self, x: np.ndarray, args: dict, layout: Any) -> float:
        g = np.asarray(layout.rows(x, args["p"])).ravel()
        return float(max(np.max(args["lbg"] - g, initial=0.0),
                         np.max(g - args["ubg"], initial=0.0),
                         np.max(args["lbx"] - x, initial=0.0),
                         np.max(x - args["ubx"], initial=0.0)))

    def shared_status(self, ok: bool, native: str) -> str:
        if ok:
            return "SOLVED_INACCURATE" if self.statuses.get(native) == "SOLVED_INACCURATE" \
                else "SOLVED"
        status = self.statuses.get(native, "OTHER")
        return "OTHER" if status in ("SOLVED", "SOLVED_INACCURATE") else status

    def succeeded(self, stats: dict, native: str) -> bool:
        return bool(stats.get("success", False))

    def solve(self, solver, args: dict[str, np.ndarray], layout: Any) -> Outcome:
        """One call; never raises (an exception is a failed outcome)."""
        t0 = time.perf_counter()
        try:
            sol = solver(**self.prepare(args, layout))
            stats = solver.stats()
        except Exception as exc:  # noqa: BLE001  (a crashing solver must not end the run)
            last = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            return Outcome(False, "NUMERICAL_ERROR", f"exception: {last}"[:200], 0, None, None,
                           None, time.perf_counter() - t0)
        dt = time.perf_counter() - t0
        native = self.native_status(stats)
        iters = int(stats.get("iter_count", 0) or 0)
        if iters < 0 or native == "Invalid_Option":  # the solver never started
            iters = 0
        ok = self.succeeded(stats, native)
        x = np.asarray(sol["x"]).ravel()
        status = self.shared_status(ok, native)
        if not ok and self.infeasible_violation is not None and status == "OTHER":
            status = self.classify(x, args, layout, iters)
            if status == "OTHER" and native in self.acceptable:  # stalled at a feasible point
                ok, status = True, "SOLVED_INACCURATE"
        return Outcome(ok, status, native, iters, x, np.asarray(sol["lam_x"]).ravel(),
                       np.asarray(sol["lam_g"]).ravel(), dt)

    def max_iter(self) -> int | None:
        return None

    def classify(self, x: np.ndarray, args: dict, layout: Any, iters: int) -> str:
        """PRIMAL_INFEASIBLE if the solver stopped (at its cap or before) at an iterate that
        violates the bounds or rows by more than `infeasible_violation`; else MAX_ITER at the
        iteration cap, OTHER before it."""
        if self.violation(x, args, layout) > self.infeasible_violation:
            return "PRIMAL_INFEASIBLE"
        cap = self.max_iter()
        return "MAX_ITER" if cap is not None and iters >= cap else "OTHER"
