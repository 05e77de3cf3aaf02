"""The NLP of one CBF-MPC robot: its config, formulation, one-time build and IPOPT call.

Thirugnanam, Zeng, Sreenath, "Safety-critical control and planning for obstacle avoidance
between polytopes with control barrier functions", ICRA 2022 (arXiv 2109.12313; the VPFM
paper's [14]), adapted to decentralized omni-directional polygon robots, one NLP each.

Robot i, horizon N, barrier steps k = 1..N_c, inputs u_k = (vx, vy, omega)_k world frame:

    min  sum_{k=1..N} c_k (w_pos ||p_k - p*||^2 + w_ang (phi_k - phi*)^2)
         + sum_{k=0..N-1} (w_input |u_k|_rho^2 + w_rate |u_k - u_{k-1}|_rho^2)
         + w_relax sum_{k=1..N_c} (omega_k - 1)^2 + w_dual sum (||lam||^2 + ||mu||^2)
         + w_soft sum_{k=1..N_c} sigma_k
    s.t. x_{k+1} = x_k + dt u_k (Euler, x_0 the current pose; states are variables with these
           equality rows, or eliminated with `shooting = "single"`; with state variables the
           last input is a state too, v_{k+1} = u_k, v_0 = u_{-1}, so that the rate cost
           |u_k - v_k|^2 stays within stage k),
         vx_k^2 + vy_k^2 <= v_max^2 (a row), |omega_k| <= omega_max and |vx|, |vy| <= v_max
           (bounds), omega_k >= 0, and for every active obstacle slot s, own convex piece p and
           k = 1..N_c, with lam (M_p,), mu (M_max,) decision variables of that (s, p, k):
           -b_p^T lam - g_s^T mu - delta_k^T R(theta_k) A_p^T lam
                 >= d_m + gamma^k (omega_k max(e, 0) + min(e, 0)) - sigma_k,  e = h0_{s,p} - d_m,
           R(theta_k) A_p^T lam + G_s^T mu = 0,   ||A_p^T lam||^2 <= 1,   lam, mu >= 0,
where sigma_k >= 0 (absent, i.e. 0: hard rows, unless w_soft > 0), c_k = 1 (c_N = w_terminal),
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

Layout (every back-end sees the same NLP): stage-wise, as structure-exploiting solvers need
it. Stage k = 0..N holds its state X_k = (x_k, v_k) (multiple shooting), then its controls: u_k
(k < N) and, for k = 1..N_c, omega_k, sigma_k and the dual sets (lam, mu) of step k; its rows
are the dynamics X_{k+1} - (x_k + dt u_k, u_k) first, then (k = 0) X_0 = (pose, u_{-1}), the
speed row of u_k and the barrier rows of step k. `Layout` holds the index of every block.

Built once per (shape, slot layout, config, back-end) through the back-end named by
`nlp_solver` (`cbf_mpc.backends`) and cached per process; `coord.controllers.cbf_mpc.controller`
fills its parameters and bounds each step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from coord.config import option
from coord.controllers.cbf_mpc import backends
from coord.controllers.cbf_mpc.dual import Piece, barrier_rows
from coord.controllers.cbf_mpc.layout import Layout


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
    nlp_solver: str = "ipopt"  # NLP back-end (`cbf_mpc.backends`): ipopt, fatrop, sqp, rti
    solver_options: dict[str, Any] = field(default_factory=dict)  # native options merged over
    # the back-end's defaults (e.g. {"ipopt.max_iter": 50}, {"qpsol": "osqp"})
    jit: bool = False  # compile the NLP's functions to C (casadi jit; needs a C compiler,
    # else the interpreted functions are kept and a warning says so)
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
    fallback: Literal["stop", "tail"] = option("stop")  # a robot whose NLP fails: "stop"
    # commands zero (the world's acceleration limits brake it, if it has any); "tail" the next
    # input of its last feasible plan, then the one after while the failures last, zero once
    # the plan has run out (what a receding-horizon controller usually keeps)
    plan_check: float | None = option(None)  # None: a solve that reports success is taken.
    # A tolerance [m]: the applied step is checked in the exact distance, and a plan whose
    # x_1 comes nearer an active slot's predicted obstacle than the barrier's right side at
    # k = 1 minus this is a failed solve (status BARRIER_VIOLATED: the robot falls back). Meant
    # for the real-time iteration, whose one QP step keeps the barrier rows only as linearized.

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
        if self.plan_check is not None and not self.plan_check >= 0:
            yield "plan_check", f"must be non-negative, got {self.plan_check}"
        if self.warm_max_iter < 1:
            yield "warm_max_iter", f"must be at least 1, got {self.warm_max_iter}"
        why = backends.problem(self.nlp_solver)
        if why:
            yield "nlp_solver", why
        if self.shooting == "single" and self.nlp_solver == "fatrop":
            yield "shooting", "fatrop needs the stage structure of multiple shooting"
        for key in self.solver_options:
            if not key.strip():
                yield "solver_options", "option names must be non-empty"


class _Problem:
    """One NLP (built once) and the index layout of its variables, rows and parameters."""

    def __init__(self, cfg: CBFMPCConfig, pieces: list[Piece], rho: float, n_slots: int,
                 m_max: int):
        import casadi as ca

        n, nc, ns, npc = cfg.horizon, cfg.cbf_steps, n_slots, len(pieces)
        self.n, self.nc, self.ns, self.npc, self.m_max = n, nc, ns, npc, m_max
        t0 = time.perf_counter()
        x0, tgt, uprev, dt = (ca.SX.sym(s, k) for s, k in
                              (("x0", 3), ("target", 3), ("uprev", 3), ("dt", 1)))
        slot_par = [ca.SX.sym(f"slot{s}", 3 * m_max + 6 + npc) for s in range(ns)]
        self.slot_p0 = 10  # parameters: x0, target, uprev, dt, then each slot's block
        self.slot_np = 3 * m_max + 6 + npc
        scale = ca.DM([1.0, 1.0, rho * rho])
        multiple = cfg.shooting == "multiple"
        lay = self.layout = Layout(cfg)
        slots = []
        for sp in slot_par:
            slots.append((ca.reshape(sp[:2 * m_max], 2, m_max).T,  # (m_max, 2), row-major
                          sp[2 * m_max:3 * m_max], sp[3 * m_max:3 * m_max + 3],
                          sp[3 * m_max + 3:3 * m_max + 6], sp[3 * m_max + 6:]))
        cost = 0
        pose, last = x0, uprev  # x_k and u_{k-1}: variables (multiple) or expressions
        if multiple:
            xk = ca.SX.sym("X0", 6)
            lay.var(("X", 0), xk)
            pose, last = xk[:3], xk[3:]
        self.dual_index, self.row_index = {}, {}  # (s, p, k) -> (lam, mu) indices; first row
        for k in range(n + 1):
            rows: list[tuple[tuple, Any, Any]] = []
            if k >= 1:  # tracking of x_k, eq. of the cost above
                c = cfg.w_terminal if k == n else 1.0
                e = pose - tgt
                cost += c * (cfg.w_pos * (e[0] ** 2 + e[1] ** 2) + cfg.w_ang * e[2] ** 2)
            if k < n:
                uk = ca.SX.sym(f"u{k}", 3)
                lay.var(("u", k), uk)
                cost += cfg.w_input * ca.dot(scale, uk * uk)
                cost += cfg.w_rate * ca.dot(scale, (uk - last) ** 2)
                nxt_pose = pose + dt * uk  # x_{k+1} = x_k + dt u_k
                if multiple:
                    xn = ca.SX.sym(f"X{k + 1}", 6)
                    rows.append((("dyn", k), xn - ca.vertcat(nxt_pose, uk), True))
                if k == 0 and multiple:
                    rows.append((("init", 0), xk - ca.vertcat(x0, uprev), True))
                rows.append((("speed", k), uk[0] ** 2 + uk[1] ** 2, False))
            if 1 <= k <= nc:
                wk = ca.SX.sym(f"omega{k}")
                lay.var(("w", k), wk)
                cost += cfg.w_relax * (wk - 1) ** 2
                sk = 0
                if cfg.w_soft > 0:  # else no slack: the barrier rows are hard
                    sk = ca.SX.sym(f"sigma{k}")
                    lay.var(("sigma", k), sk)
                    cost += cfg.w_soft * sk
                for s, (gm, gv, opose, ovel, h0) in enumerate(slots):
                    for p, piece in enumerate(pieces):
                        lam = ca.SX.sym(f"l{s}_{p}_{k}", piece.m)
                        mu = ca.SX.sym(f"m{s}_{p}_{k}", m_max)
                        self.dual_index[s, p, k] = (lay.var(("lam", s, p, k), lam),
                                                    lay.var(("mu", s, p, k), mu))
                        hd, eq, nrm = barrier_rows(ca, lam, mu, piece.A, piece.b, gm, gv,
                                                   pose, opose + k * dt * ovel)
                        # omega_k relaxes only the decay of a positive h0 - d_m; inside the
                        # margin the recovery h_k >= gamma^k h_0 is kept as is (rhs_terms)
                        rhs = barrier_rhs(ca, h0[p], cfg.margin, cfg.gamma ** k, wk)
                        rows.append((("bar", s, p, k), ca.vertcat(hd - rhs + sk, eq, nrm),
                                     [False, True, True, False]))  # eq: equalities if active
                        cost += cfg.w_dual * (ca.sumsqr(lam) + ca.sumsqr(mu))
            for key, expr, equality in rows:
                idx = lay.row(key, expr, equality)
                if key[0] == "bar":
                    self.row_index[key[1:]] = int(idx[0])
            if k < n:
                if multiple:
                    lay.var(("X", k + 1), xn)
                    pose, last = xn[:3], xn[3:]
                else:
                    pose, last = nxt_pose, uk
        # block indices the controller fills
        self.u_idx = lay.stack("u")  # (n, 3)
        self.x_idx = lay.stack("X") if multiple else None  # (n + 1, 6): X_0..X_N
        self.w_idx = lay.stack("w")[:, 0]
        self.sigma_idx = lay.stack("sigma")[:, 0] if cfg.w_soft > 0 else np.zeros(0, int)
        self.speed_rows = np.array([lay.g["speed", k][0] for k in range(n)])
        self.slot_z = [np.concatenate([np.concatenate(self.dual_index[s, p, k])
                                       for p in range(npc) for k in range(1, nc + 1)])
                       for s in range(ns)]
        self.slot_g = [np.concatenate([np.arange(self.row_index[s, p, k],
                                                 self.row_index[s, p, k] + 4)
                                       for p in range(npc) for k in range(1, nc + 1)])
                       for s in range(ns)]
        z, g = ca.vertcat(*lay.z_syms), ca.vertcat(*lay.g_exprs)
        par = ca.vertcat(x0, tgt, uprev, dt, *slot_par)
        self.nz, self.ng, self.np_ = z.numel(), g.numel(), par.numel()
        self.rows = ca.Function("rows", [z, par], [g])  # the constraint rows, for checks
        nlp = {"x": z, "f": cost, "g": g, "p": par}
        self.equality = lay.equality
        self.backend = backends.make(cfg.nlp_solver, cfg.solver_options)
        self.solvers = {}  # "cold": primal guess only; "warm": also the previous multipliers
        warm_kinds = ("cold", "warm") if cfg.warm_start and self.backend.warm_capable else ("cold",)
        try:
            for kind in warm_kinds:
                self.solvers[kind] = self.backend.build(f"cbf_mpc_{kind}", nlp, self,
                                                        kind == "warm")
        except RuntimeError as exc:
            from coord.errors import CoordError
            raise CoordError(f"cannot build the {cfg.nlp_solver} NLP solver: "
                             f"{str(exc).strip().splitlines()[-1]}", field="nlp_solver") from None
        self.build_s = time.perf_counter() - t0
        # bound templates: inactive slots have lam = mu = 0 and free rows
        self.lbx, self.ubx = np.zeros(self.nz), np.zeros(self.nz)
        if multiple:
            self.lbx[self.x_idx], self.ubx[self.x_idx] = -np.inf, np.inf
        self.ubx[self.w_idx] = np.inf
        self.ubx[self.sigma_idx] = np.inf
        self.lbg, self.ubg = np.full(self.ng, -np.inf), np.full(self.ng, np.inf)
        for key, idx in lay.g.items():
            if key[0] in ("dyn", "init"):
                self.lbg[idx], self.ubg[idx] = 0.0, 0.0
        self.shift_z, self.shift_g = lay.shift("z"), lay.shift("g")

    @property
    def cfg(self) -> CBFMPCConfig:
        return self.layout.cfg


def rhs_terms(ca, h0, margin: float):
    """(max(h0 - d_m, 0), min(h0 - d_m, 0)) of `barrier_rhs`. omega_k >= 0 scales only a
    positive h0 - d_m (omega_k < 1 loosens the decay toward h_k >= d_m). Inside the margin it
    would loosen by omega_k > 1 without bound (at omega_k = d_m / (gamma^k (d_m - h0)) the
    right side is 0, which lam = mu = 0 satisfy: robots within the margin could close the last
    gap); there the row is d_m - gamma^k (d_m - h0) > 0, brought back at the rate gamma."""
    e = h0 - margin
    return ca.fmax(e, 0), ca.fmin(e, 0)


def barrier_rhs(ca, h0, margin: float, gamma_k, omega_k):
    """The barrier's right side at step k, d_m + gamma^k (omega_k pos + neg) (`rhs_terms`)."""
    pos, neg = rhs_terms(ca, h0, margin)
    return margin + gamma_k * (omega_k * pos + neg)


PROBLEM_CACHE: dict[tuple, _Problem] = {}


def cached_problem(cfg: CBFMPCConfig, pieces: list[Piece], rho: float, n_slots: int,
             m_max: int) -> tuple[_Problem, bool]:
    """The cached NLP of this layout, and whether it was built now."""
    key = (repr(cfg), tuple(p.vertices.tobytes() for p in pieces), rho, n_slots, m_max)
    if key in PROBLEM_CACHE:
        return PROBLEM_CACHE[key], False
    PROBLEM_CACHE[key] = prob = _Problem(cfg, pieces, rho, n_slots, m_max)
    return prob, True
