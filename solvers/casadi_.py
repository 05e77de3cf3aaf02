"""CasADi ``conic`` back-ends: "casadi-qpoases", "casadi-osqp", "casadi-daqp".

One registered name per plugin (a plugin is a solver, so it belongs in the name, not in
``Settings``). ``casadi.conic("qp", plugin, {"h": dense(n, n), "a": dense(m, n)}, opts)`` is
built once per shape ``(n, m)`` (per-instance LRU cache; a hit reports
``build_time_s == 0.0``) and called with numeric ``h, g, a, lba, uba, lbx=-inf, ubx=inf``
and, when ``settings.warm_start``, ``x0`` / ``lam_a0`` of the previous ok solve. All rows
go to ``a`` (single-variable rows are not turned into ``lbx``/``ubx``). Cones: UNSUPPORTED.

Refused plugins: ``qrqp`` (returned wrong answers flagged as success in 24 of 1000
random cases) and ``hpipm`` (segfaulted with a dense H and no rows).

Printing: the qpOASES banner and casadi messages go through Python's ``sys.stdout`` and are
dropped with ``quiet_stdout``; casadi's bundled OSQP 1.0 prints "Polishing not needed" from
C, past ``sys.stdout``, so casadi-osqp always runs with polishing off.

A plugin's claimed success is verified: ``x``/``lam_a`` must pass ``kkt_ok`` with
``tol = max(100 * max(eps_abs, eps_rel), 1e-6)``, else NUMERICAL_ERROR with
``info["message"]`` (qpOASES reports "Successful return." with x ~ 1e12 on an unbounded QP).

Status mapping (``stats()["return_status"]``):
- qpoases: success -> SOLVED; text with "infeasib" -> PRIMAL_INFEASIBLE; "unbounded" ->
  DUAL_INFEASIBLE; "maximum number" / "nwsr" -> MAX_ITER; "cpu time" -> TIME_LIMIT;
  else NUMERICAL_ERROR.
- osqp: "solved" -> SOLVED; "solved inaccurate" -> SOLVED_INACCURATE; "primal infeasible*"
  -> PRIMAL_INFEASIBLE; "dual infeasible*" -> DUAL_INFEASIBLE; "maximum iterations
  reached" -> MAX_ITER; "run time limit reached" -> TIME_LIMIT; "problem non convex" ->
  INVALID_PROBLEM; else OTHER.
- daqp (exit flag): 1, 2 -> SOLVED; -1 -> PRIMAL_INFEASIBLE; -3 -> DUAL_INFEASIBLE; -4 ->
  MAX_ITER; -5 -> INVALID_PROBLEM; -2, -6 -> NUMERICAL_ERROR; else (0 was seen for
  P = 0 without rows) OTHER.
- a casadi exception -> NUMERICAL_ERROR.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from solvers._common import LRUCache, clock, finish, quiet_stdout
from solvers.base import QP, Settings, Solution, SolverBase, Status
from solvers.kkt import kkt_ok

PLUGINS = ("qpoases", "osqp", "daqp")
REFUSED = {
    "qrqp": "qrqp returned wrong answers flagged as success (24 of 1000 random QPs)",
    "hpipm": "hpipm segfaulted with a dense H and no rows",
}

_OSQP = {
    "solved": Status.SOLVED,
    "solved inaccurate": Status.SOLVED_INACCURATE,
    "primal infeasible": Status.PRIMAL_INFEASIBLE,
    "primal infeasible inaccurate": Status.PRIMAL_INFEASIBLE,
    "dual infeasible": Status.DUAL_INFEASIBLE,
    "dual infeasible inaccurate": Status.DUAL_INFEASIBLE,
    "maximum iterations reached": Status.MAX_ITER,
    "run time limit reached": Status.TIME_LIMIT,
    "problem non convex": Status.INVALID_PROBLEM,
}
_DAQP = {1: Status.SOLVED, 2: Status.SOLVED, -1: Status.PRIMAL_INFEASIBLE,
         -2: Status.NUMERICAL_ERROR, -3: Status.DUAL_INFEASIBLE, -4: Status.MAX_ITER,
         -5: Status.INVALID_PROBLEM, -6: Status.NUMERICAL_ERROR}


def map_status(plugin: str, stats: dict[str, Any]) -> Status:
    """Our status for a plugin's ``stats()``."""
    native = stats.get("return_status")
    if plugin == "daqp":
        try:
            return _DAQP.get(int(native), Status.OTHER)
        except (TypeError, ValueError):
            return Status.OTHER
    text = str(native).strip().lower()
    if plugin == "osqp":
        return _OSQP.get(text, Status.OTHER)
    if stats.get("success"):
        return Status.SOLVED
    for needle, status in (("infeasib", Status.PRIMAL_INFEASIBLE),
                           ("unbounded", Status.DUAL_INFEASIBLE),
                           ("maximum number", Status.MAX_ITER), ("nwsr", Status.MAX_ITER),
                           ("cpu time", Status.TIME_LIMIT)):
        if needle in text:
            return status
    return Status.NUMERICAL_ERROR


def plugin_options(plugin: str, s: Settings) -> dict[str, Any]:
    """``Settings`` as ``casadi.conic`` options for ``plugin``."""
    opts: dict[str, Any] = {"error_on_fail": False, "print_time": False}
    if plugin == "qpoases":
        opts.update(printLevel="medium" if s.verbose else "none", nWSR=int(s.max_iter))
        if s.time_limit_s is not None:
            opts["CPUtime"] = float(s.time_limit_s)
    elif plugin == "osqp":
        opts["osqp"] = {"verbose": bool(s.verbose), "eps_abs": s.eps_abs, "eps_rel": s.eps_rel,
                        "max_iter": int(s.max_iter), "polishing": False}
        opts.update(warm_start_primal=bool(s.warm_start), warm_start_dual=bool(s.warm_start))
    else:
        opts["daqp"] = {"iter_limit": int(s.max_iter), "primal_tol": min(s.eps_abs, 1e-6)}
    return opts


class CasadiSolver(SolverBase):
    """A ``casadi.conic`` plugin with per-shape caching and warm starts."""

    def __init__(self, settings: Settings | None = None, plugin: str = "qpoases",
                 cache_size: int = 16) -> None:
        super().__init__(settings)
        if plugin in REFUSED:
            raise ValueError(f"casadi plugin {plugin!r} is refused: {REFUSED[plugin]}")
        if plugin not in PLUGINS:
            raise ValueError(f"unknown casadi plugin {plugin!r}; supported: {PLUGINS}")
        import casadi  # noqa: F401  (fail early if missing)

        self.plugin = plugin
        self.name = f"casadi-{plugin}"
        self._opts = plugin_options(plugin, self.settings)
        # a claimed success is checked to 100 x the tolerance, at most 1e-3 (casadi-osqp
        # runs unpolished, so 1e-3 settings would otherwise accept 0.1 violations)
        self._tol = min(max(100.0 * max(self.settings.eps_abs, self.settings.eps_rel), 1e-6),
                        1e-3)
        self._cache = LRUCache(cache_size)

    def _entry(self, n: int, m: int) -> dict[str, Any]:
        import casadi as ca

        with quiet_stdout(not self.settings.verbose):
            fn = ca.conic("qp", self.plugin,
                          {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)},
                          self._opts)
        zx, za = ca.DM.zeros(n, 1), ca.DM.zeros(m, 1)
        entry = {"fn": fn, "x0": zx, "lam0": za, "zx": zx, "za": za,
                 "lbx": ca.DM(np.full(n, -np.inf)), "ubx": ca.DM(np.full(n, np.inf))}
        self._cache.put((n, m), entry)
        return entry

    def solve(self, qp: QP) -> Solution:
        if qp.cones:
            return self.unsupported(f"{self.name} has no cones; use solvers.polygon")
        import casadi as ca

        n, m = qp.n, qp.m
        t0 = clock()
        entry = self._cache.get((n, m))
        hit, build = entry is not None, 0.0
        if entry is None:
            entry = self._entry(n, m)
            build = clock() - t0
            t0 = clock()
        A = qp.A if m else np.zeros((0, n))
        lo = qp.l if m else np.zeros(0)
        up = qp.u if m else np.zeros(0)
        # constants and the warm start stay casadi DMs: each numpy -> DM conversion costs
        args = [ca.DM(qp.P), ca.DM(qp.q), ca.DM(A), ca.DM(lo), ca.DM(up), entry["lbx"],
                entry["ubx"], entry["x0"], entry["zx"], entry["lam0"], ca.DM(), ca.DM()]
        try:
            with quiet_stdout(not self.settings.verbose):
                out = entry["fn"].call(args)
                stats = entry["fn"].stats()
        except RuntimeError as exc:
            self._cache.pop((n, m), None)
            return finish(qp, self.name, Status.NUMERICAL_ERROR, None, None, iterations=None,
                          build_time_s=build, solve_time_s=clock() - t0,
                          info={"native_status": "exception", "message": str(exc)})
        x = np.fromiter(out[0].nonzeros(), float, n)
        y = np.fromiter(out[2].nonzeros(), float, m)
        status = map_status(self.plugin, stats)
        info: dict[str, Any] = {"native_status": str(stats.get("return_status")),
                                "cache_hit": hit, "success": bool(stats.get("success"))}
        if status.ok and not kkt_ok(qp, x, y, self._tol):
            status = Status.NUMERICAL_ERROR
            info["message"] = "plugin reported success but the KKT check failed"
        t1 = clock()  # the KKT verification is part of this back-end's per-call cost
        if self.settings.warm_start and status.ok:
            entry["x0"], entry["lam0"] = out[0], out[2]
        else:
            entry["x0"], entry["lam0"] = entry["zx"], entry["za"]
        iters = stats.get("iter_count")
        iters = int(iters) if isinstance(iters, (int, float)) and iters >= 0 else None
        return finish(qp, self.name, status, x, y, iterations=iters, build_time_s=build,
                      solve_time_s=t1 - t0, info=info)
