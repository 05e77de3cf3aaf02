"""The NLP of one CBF-MPC robot: its config, formulation, one-time build and IPOPT call.

Thirugnanam, Zeng, Sreenath, "Duality-based convex optimization for real-time obstacle
avoidance between polytopes with control barrier functions", ICRA 2022 (arXiv 2109.12313),
adapted to decentralized omni-directional polygon robots: every robot solves its own NLP.

Robot i, horizon N, barrier steps k = 1..N_c, inputs u_k = (vx, vy, omega)_k world frame:

    min  sum_{k=1..N} c_k (w_pos ||p_k - p*||^2 + w_ang (phi_k - phi*)^2)
         + sum_{k=0..N-1} (w_input |u_k|_rho^2 + w_rate |u_k - u_{k-1}|_rho^2)
         + w_relax sum_{k=1..N_c} (omega_k - 1)^2 + w_dual sum (||lam||^2 + ||mu||^2)
         + w_soft sum_{k=1..N_c} sigma_k
    s.t. x_{k+1} = x_k + dt u_k (Euler, x_0 the current pose; states are variables with these
           equality rows, or eliminated with `shooting = "single"`),
         vx_k^2 + vy_k^2 <= v_max^2 (a row), |omega_k| <= omega_max and |vx|, |vy| <= v_max
           (bounds), omega_k >= 0, and for every active obstacle slot s, own convex piece p and
           k = 1..N_c, with lam (M_p,), mu (M_max,) decision variables of that (s, p, k):
           -b_p^T lam - g_s^T mu - delta_k^T R(theta_k) A_p^T lam
                 >= d_m + gamma^k (omega_k max(e, 0) + min(e, 0)) - sigma_k,  e = h0_{s,p} - d_m,
           R(theta_k) A_p^T lam + G_s^T mu = 0,   ||A_p^T lam||^2 <= 1,   lam, mu >= 0,
where sigma_k >= 0 (held at 0, hard rows, unless w_soft > 0), c_k = 1 (c_N = w_terminal),
|u|_rho^2 = vx^2 + vy^2 + (rho omega)^2 with rho the robot's circumradius (omega as rim speed), phi* = phi_0 + wrap(phi_target - phi_0) (the wrapped
orientation error is quadratic), {A_p y <= b_p} the robot's piece and {G_s y <= g_s} the
obstacle's in their body frames (unit rows), (theta_k, delta_k) = (phi_k - phi_s,k,
R(phi_s,k)^T (t_k - t_s,k)) the robot's step-k pose relative to the obstacle piece's predicted
pose (constant velocity: pose_s + k dt vel_s, its velocity of the last step; walls static),
h0 the current piece-to-piece distance, d_m = `margin`. omega_k relaxes the decay only where
h0 >= d_m (the right side stays >= d_m); a pair already inside the margin must move back toward
it at the rate gamma, unrelaxed (an omega_k > 1 there would let the right side reach 0, a row
that lam = mu = 0 satisfy: no barrier at all; see `rhs_terms`). The left side of the first row is the
dual objective of the distance program (see `cbf_mpc.dual`): for any feasible (lam, mu) it is
a lower bound of the distance at step k, so the barrier (with sigma_k = 0) holds for the true
distance.

Built once per (shape, slot layout, config) as a casadi SX `nlpsol` and cached per process;
`coord.controllers.cbf_mpc.controller` fills its parameters and bounds each step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from coord.controllers.cbf_mpc.dual import Piece, barrier_rows

_DEFAULT_OPTIONS: dict[str, Any] = {
    "print_time": False, "error_on_fail": False,
    "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.linear_solver": "mumps",
    "ipopt.max_iter": 100, "ipopt.tol": 1e-4, "ipopt.acceptable_tol": 1e-3,
    "ipopt.acceptable_constr_viol_tol": 1e-4, "ipopt.acceptable_iter": 5,
}
_WARM_OPTIONS: dict[str, Any] = {
    "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.mu_init": 1e-4,
}


@dataclass(frozen=True)
class CBFMPCConfig:
    """CBF-MPC parameters. horizon, cbf_steps and gamma are the published method's; weights, margin,
    K and the solver settings are our choices (none are published for this use)."""

    horizon: int = 11  # N, prediction steps (published: 11)
    cbf_steps: int = 6  # N_c, barrier constraints on steps 1..N_c (published: 6)
    gamma: float = 0.8  # decay rate of the discrete-time CBF (published: 0.8)
    margin: float = 0.1  # d_m [m], safety margin in the barrier: about one step at the
    # fastest speed (v_max dt = 1 m/s x 0.1 s), the error of one mispredicted neighbour step
    max_neighbors: int = 6  # K robot slots (nearest first within the sensing radius)
    prediction: Literal["constant_velocity", "static"] = "constant_velocity"  # neighbours'
    # poses over the horizon: at their velocity of the last step, or held at the current pose
    w_pos: float = 1.0  # position tracking [1/m^2]
    w_ang: float = 0.1  # orientation tracking [1/rad^2]
    w_terminal: float = 5.0  # multiplies the tracking weights at k = N
    w_input: float = 0.01  # input regularization (omega as rim speed)
    w_rate: float = 0.1  # input rate regularization, u_{-1} the last command
    w_relax: float = 100.0  # penalty on (omega_k - 1)^2 of the relaxation variables (a weak
    # one lets omega_k -> 0, i.e. h_k >= d_m at once: robots then close gaps in one step)
    w_soft: float = 0.0  # 0: hard barrier rows (a squeezed robot's NLP can be infeasible: it
    # brakes); > 0: each step's rows may be violated by sigma_k >= 0 at the cost w_soft sigma_k
    # (an exact L1 penalty: feasible problems keep their solution when w_soft exceeds the sum
    # of step k's row multipliers), so every NLP stays feasible and the robot does its best;
    # a plan with sigma_k > 0 no longer bounds the distance by the barrier
    w_dual: float = 1e-2  # regularization ||lam||^2 + ||mu||^2 (curvature for IPOPT; any
    # feasible dual pair still bounds the distance from below, so safety is unaffected)
    barrier: bool = True  # False: no barrier constraints (plain tracking MPC)
    dt: float = 0.1  # Euler step [s] when the world does not carry the simulation's dt
    # (World.dt) and until two calls reveal it
    solver: str = "ipopt"  # casadi nlpsol plugin
    solver_options: dict[str, Any] = field(default_factory=dict)  # merged over the defaults
    warm_start: bool = False  # True: first try IPOPT warm-started with the shifted previous
    # multipliers (mu_init 1e-4, at most warm_max_iter iterations) and, if that fails, re-solve
    # cold. Off by default: on recorded dense (Table I, r = 0.9) problems the warm attempt hit
    # its cap in ~44 % of steps, and the cold solve from the same shifted primal guess alone
    # solved as many problems at ~25 % less time (median 33 vs 44 ms, mean 58 vs 77 ms)
    warm_max_iter: int = 25  # iteration cap of the warm attempt
    shooting: Literal["multiple", "single"] = "multiple"  # states as variables, or eliminated
    dual_init: Literal["predicted", "current"] = "predicted"  # dual variables' initial guess:
    # the closed-form distance duals at the guess's predicted poses of step k, or (the original)
    # those of the current distance for every step (then only for slots new this step)

    def check(self):
        if self.horizon < 1:
            yield "horizon", f"must be at least 1, got {self.horizon}"
        if not 1 <= self.cbf_steps <= self.horizon:
            yield "cbf_steps", f"must be in 1..horizon ({self.horizon}), got {self.cbf_steps}"
        if not 0 < self.gamma <= 1:
            yield "gamma", f"must be in (0, 1], got {self.gamma}"
        if not self.margin >= 0:
            yield "margin", f"must be non-negative, got {self.margin}"
        if self.max_neighbors < 0:
            yield "max_neighbors", f"must be non-negative, got {self.max_neighbors}"
        if not self.w_pos > 0:
            yield "w_pos", f"must be positive, got {self.w_pos}"
        for name in ("w_ang", "w_terminal", "w_input", "w_rate", "w_relax", "w_soft", "w_dual"):
            if not getattr(self, name) >= 0:
                yield name, f"must be non-negative, got {getattr(self, name)}"
        if self.warm_max_iter < 1:
            yield "warm_max_iter", f"must be at least 1, got {self.warm_max_iter}"
        if not self.dt > 0:
            yield "dt", f"must be positive, got {self.dt}"
        if not self.solver.strip():
            yield "solver", "must name a casadi nlpsol plugin (e.g. 'ipopt')"
        for key in self.solver_options:
            if not key.strip():
                yield "solver_options", "option names must be non-empty"

    def options(self, warm: bool = False) -> dict[str, Any]:
        """nlpsol options: our IPOPT defaults, then `solver_options`; for the warm-start
        solver also IPOPT's warm-start settings and at most `warm_max_iter` iterations."""
        ipopt = self.solver == "ipopt"
        opts = dict(_DEFAULT_OPTIONS) if ipopt else {}
        opts.update(self.solver_options)
        if ipopt and warm:
            opts.update(_WARM_OPTIONS)
            opts["ipopt.max_iter"] = min(self.warm_max_iter, opts.get("ipopt.max_iter", 3000))
        return opts


class _Problem:
    """One NLP (built once) and the index layout of its variables, rows and parameters."""

    def __init__(self, cfg: CBFMPCConfig, pieces: list[Piece], rho: float, n_slots: int,
                 m_max: int):
        import casadi as ca

        n, nc, ns, npc = cfg.horizon, cfg.cbf_steps, n_slots, len(pieces)
        self.n, self.nc, self.ns, self.npc, self.m_max = n, nc, ns, npc, m_max
        t0 = time.perf_counter()
        u = ca.SX.sym("u", 3, n)
        w = ca.SX.sym("omega", nc)
        sigma = ca.SX.sym("sigma", nc)  # soft-margin slack of step k's barrier rows
        x0, tgt, uprev, dt = (ca.SX.sym(s, k) for s, k in
                              (("x0", 3), ("target", 3), ("uprev", 3), ("dt", 1)))
        slot_par = [ca.SX.sym(f"slot{s}", 3 * m_max + 6 + npc) for s in range(ns)]
        self.slot_p0 = 10  # parameters: x0, target, uprev, dt, then each slot's block
        self.slot_np = 3 * m_max + 6 + npc
        scale = ca.DM([1.0, 1.0, rho * rho])
        multiple = cfg.shooting == "multiple"
        xvar = ca.SX.sym("x", 3, n) if multiple else ca.SX(3, 0)
        x, cost, prev = x0, 0, uprev
        xs, dyn = [], []
        for k in range(n):
            uk = u[:, k]
            cost += cfg.w_input * ca.dot(scale, uk * uk)
            cost += cfg.w_rate * ca.dot(scale, (uk - prev) ** 2)
            prev = uk
            if multiple:  # x_{k+1} - x_k - dt u_k = 0
                dyn.append(xvar[:, k] - x - dt * uk)
                x = xvar[:, k]
            else:  # states eliminated
                x = x + dt * uk
            xs.append(x)
            c = cfg.w_terminal if k == n - 1 else 1.0
            e = x - tgt
            cost += c * (cfg.w_pos * (e[0] ** 2 + e[1] ** 2) + cfg.w_ang * e[2] ** 2)
        cost += cfg.w_relax * ca.sumsqr(w - 1) + cfg.w_soft * ca.sum1(sigma)
        rows = [u[0, :].T ** 2 + u[1, :].T ** 2, *dyn]  # speed rows (n,), dynamics (3n,)
        # z = [u (3n), x_1..x_n (3n, multiple shooting only), omega (nc), duals, sigma (nc)]
        self.x_at = 3 * n if multiple else None
        self.w_at = 6 * n if multiple else 3 * n
        duals, self.dual_index = [], {}  # (s, p, k) -> (lam slice, mu slice) in z
        z_at = self.w_at + nc
        self.row_index = {}  # (s, p, k) -> first of its 4 rows
        g_at = g_at0 = 4 * n if multiple else n
        for s in range(ns):
            sp = slot_par[s]
            gm = ca.reshape(sp[:2 * m_max], 2, m_max).T  # (m_max, 2), row-major input
            gv = sp[2 * m_max:3 * m_max]
            pose, vel = sp[3 * m_max:3 * m_max + 3], sp[3 * m_max + 3:3 * m_max + 6]
            h0 = sp[3 * m_max + 6:]
            for p, piece in enumerate(pieces):
                for k in range(1, nc + 1):
                    lam, mu = ca.SX.sym(f"l{s}_{p}_{k}", piece.m), ca.SX.sym(f"m{s}_{p}_{k}", m_max)
                    duals += [lam, mu]
                    self.dual_index[s, p, k] = (slice(z_at, z_at + piece.m),
                                                slice(z_at + piece.m, z_at + piece.m + m_max))
                    z_at += piece.m + m_max
                    hd, eq, nrm = barrier_rows(ca, lam, mu, piece.A, piece.b, gm, gv,
                                               xs[k - 1], pose + k * dt * vel)
                    # omega_k relaxes only the decay of a positive h0 - d_m; inside the
                    # margin the recovery h_k >= gamma^k h_0 is kept as is (see rhs_terms)
                    pos, neg = rhs_terms(ca, h0[p], cfg.margin)
                    rhs = cfg.margin + cfg.gamma ** k * (w[k - 1] * pos + neg)
                    rows += [hd - rhs + sigma[k - 1], eq, nrm]
                    cost += cfg.w_dual * (ca.sumsqr(lam) + ca.sumsqr(mu))
                    self.row_index[s, p, k] = g_at
                    g_at += 4
        self.slot_z = [slice(self.dual_index[s, 0, 1][0].start,
                             self.dual_index[s, npc - 1, nc][1].stop) for s in range(ns)]
        self.slot_g = [slice(self.row_index[s, 0, 1], self.row_index[s, npc - 1, nc] + 4)
                       for s in range(ns)]
        self.sigma_at = z_at
        z = ca.vertcat(ca.vec(u), ca.vec(xvar), w, *duals, sigma)
        par = ca.vertcat(x0, tgt, uprev, dt, *slot_par)
        g = ca.vertcat(*rows)
        self.nz, self.ng, self.np_ = z.numel(), g.numel(), par.numel()
        self.rows = ca.Function("rows", [z, par], [g])  # the constraint rows, for checks
        nlp = {"x": z, "f": cost, "g": g, "p": par}
        self.solvers = {}  # "cold": primal guess only; "warm": also the previous multipliers
        try:
            for kind in ("cold", "warm") if cfg.warm_start else ("cold",):
                self.solvers[kind] = ca.nlpsol(f"cbf_mpc_{kind}", cfg.solver, nlp,
                                               cfg.options(kind == "warm"))
        except RuntimeError as exc:
            from coord.errors import CoordError
            raise CoordError(f"cannot build the NLP solver: {str(exc).strip().splitlines()[-1]}",
                             field="solver") from None
        self.build_s = time.perf_counter() - t0
        # bound templates: inactive slots have lam = mu = 0 and free rows
        self.lbx, self.ubx = np.zeros(self.nz), np.zeros(self.nz)
        self.lbx[3 * n:self.w_at], self.ubx[3 * n:self.w_at] = -np.inf, np.inf  # states
        self.lbx[self.w_at:self.w_at + nc], self.ubx[self.w_at:self.w_at + nc] = 0.0, np.inf
        if cfg.w_soft > 0:  # else sigma = 0 is fixed: the barrier rows are hard
            self.ubx[self.sigma_at:] = np.inf
        self.lbg, self.ubg = np.full(self.ng, -np.inf), np.full(self.ng, np.inf)
        self.lbg[n:g_at0], self.ubg[n:g_at0] = 0.0, 0.0  # dynamics
        self.shift_z = self._shift(n, nc, pieces, z_size=self.nz)
        self.shift_g = self._shift_rows(n, nc)

    def _shift(self, n, nc, pieces, z_size) -> np.ndarray:
        """Index map of a one-step shift of z (step k takes step k + 1, the last repeats)."""
        idx = np.arange(z_size)
        uk = np.minimum(np.arange(n) + 1, n - 1)
        idx[:3 * n] = (3 * uk[:, None] + np.arange(3)).ravel()
        if self.x_at is not None:
            idx[3 * n:6 * n] = 3 * n + idx[:3 * n]
        idx[self.w_at:self.w_at + nc] = self.w_at + np.minimum(np.arange(nc) + 1, nc - 1)
        idx[self.sigma_at:] = self.sigma_at + np.minimum(np.arange(nc) + 1, nc - 1)
        for (s, p, k), (ls, ms) in self.dual_index.items():
            ls2, ms2 = self.dual_index[s, p, min(k + 1, nc)]
            idx[ls], idx[ms] = np.arange(ls2.start, ls2.stop), np.arange(ms2.start, ms2.stop)
        return idx

    def _shift_rows(self, n, nc) -> np.ndarray:
        idx = np.arange(self.ng)
        idx[:n] = np.minimum(np.arange(n) + 1, n - 1)
        if self.x_at is not None:
            idx[n:4 * n] = n + (3 * idx[:n, None] + np.arange(3)).ravel()
        for (s, p, k), r in self.row_index.items():
            r2 = self.row_index[s, p, min(k + 1, nc)]
            idx[r:r + 4] = np.arange(r2, r2 + 4)
        return idx


def rhs_terms(ca, h0, margin: float):
    """(max(h0 - d_m, 0), min(h0 - d_m, 0)): the barrier's right side is
    d_m + gamma^k (omega_k pos + neg). The relaxation omega_k >= 0 scales only a positive
    h0 - d_m, where omega_k < 1 loosens the decay toward h_k >= d_m. Inside the margin
    (h0 < d_m) it would loosen by omega_k > 1, without bound: at omega_k = d_m / (gamma^k
    (d_m - h0)) the right side is 0, which lam = mu = 0 satisfy, so the barrier vanished and
    robots that had come within the margin could close the last gap (the collisions of the
    dense antipodal runs). There the row is d_m - gamma^k (d_m - h0) > 0 instead: the distance
    is brought back toward the margin at the rate gamma, never relaxed."""
    e = h0 - margin
    return ca.fmax(e, 0), ca.fmin(e, 0)


PROBLEM_CACHE: dict[tuple, _Problem] = {}


def cached_problem(cfg: CBFMPCConfig, pieces: list[Piece], rho: float, n_slots: int,
             m_max: int) -> tuple[_Problem, bool]:
    """The cached NLP of this layout, and whether it was built now."""
    key = (repr(cfg), tuple(p.vertices.tobytes() for p in pieces), rho, n_slots, m_max)
    if key in PROBLEM_CACHE:
        return PROBLEM_CACHE[key], False
    PROBLEM_CACHE[key] = prob = _Problem(cfg, pieces, rho, n_slots, m_max)
    return prob, True


# IPOPT return statuses in the names of the shared solver statuses (solvers.Status)
_STATUS = {"Solve_Succeeded": "SOLVED", "Solved_To_Acceptable_Level": "SOLVED_INACCURATE",
           "Infeasible_Problem_Detected": "PRIMAL_INFEASIBLE",
           "Maximum_Iterations_Exceeded": "MAX_ITER", "Maximum_CpuTime_Exceeded": "TIME_LIMIT",
           "Maximum_WallTime_Exceeded": "TIME_LIMIT", "Invalid_Option": "UNSUPPORTED",
           "Diverging_Iterates": "NUMERICAL_ERROR", "Restoration_Failed": "NUMERICAL_ERROR",
           "Error_In_Step_Computation": "NUMERICAL_ERROR",
           "Search_Direction_Becomes_Too_Small": "NUMERICAL_ERROR",
           "Invalid_Number_Detected": "NUMERICAL_ERROR",
           "Not_Enough_Degrees_Of_Freedom": "INVALID_PROBLEM"}


def run_solver(solver, args: dict) -> tuple[bool, str, int, dict | None]:
    """One nlpsol call: (success, native return status, iterations, solution); never raises."""
    try:
        sol = solver(**args)
        stats = solver.stats()
    except Exception as exc:  # noqa: BLE001  (a crashing solver must not end the run)
        return False, f"exception: {exc}"[:200], 0, None
    status = str(stats.get("return_status"))
    iters = int(stats.get("iter_count", 0))
    if iters < 0 or status == "Invalid_Option":  # IPOPT never started: the count is unset
        iters = 0
    return bool(stats.get("success", False)), status, iters, sol


def shared_status(ok: bool, native: str) -> str:
    if ok:
        return "SOLVED_INACCURATE" if native == "Solved_To_Acceptable_Level" else "SOLVED"
    return _STATUS.get(native, "OTHER")
