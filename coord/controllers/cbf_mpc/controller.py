"""CBF-MPC: duality-based control barrier functions between polytopes in an NMPC (baseline).

Thirugnanam, Zeng, Sreenath, ICRA 2022 (arXiv 2109.12313), adapted to decentralized
omni-directional polygon robots: every robot solves its own NLP (`cbf_mpc.nlp`) each step.

Slots: up to K = `max_neighbors` robots within the sensing radius (polygon distance), the K
nearest, each with P_max slots (P_max: most convex pieces of any robot), plus one slot per
convex wall piece and one for the user (its disc as the circumscribed hexagon, predicted at
constant velocity), each active within the sensing radius. A robot keeps its slot while it stays
among the K nearest. Inactive slots have lam = mu = 0 fixed by bounds (IPOPT drops fixed
variables) and free rows, so one NLP is built per robot shape and slot count and only
re-parameterized. Cost per robot: N_c * P_i * S dual sets, each M_p + M_max variables and
4 rows (S = K P_max + wall pieces, M_max the most edges of an obstacle piece); a non-convex
robot of P_i pieces thus costs P_i times a convex one, and a non-convex world P_max times.

Solving: each NLP is built once per (shape, slot layout, config) through the NLP back-end
named by `nlp_solver` (`cbf_mpc.backends`: ipopt, the default and reference; fatrop; sqp) and
cached per process. Each step starts from the previous solution shifted by one step (states
rolled out from the current pose), with the dual variables of every active (s, p, k) set to the
closed-form distance duals at that guess's step-k poses (`dual_init = "predicted"`; "current":
the current distance's duals, for new slots only) and omega_k the value closest to 1 keeping
the guess feasible (at most 1). The back-end solves it from that primal guess with its own
multipliers; with `warm_start = true` (IPOPT, SQP) it first tries a warm start (the shifted
lam_x, lam_g; for IPOPT mu_init 1e-4, at most `warm_max_iter` iterations) and re-solves cold
only if that fails. A failed solve (no success, or an exception) is recorded in the step's
solver_calls (status, native status, iterations, solve_s, and python_s: the robot's work
around the solve, of it select_s for the neighbour selection) and that robot falls back
(`fallback`: it commands zero, or the next input of its last feasible plan). The robots' NLPs of a step are independent (each reads only its own
previous solution): with several cores they are solved in parallel by forked solver
processes (`cbf_mpc.pool`, `COORD_NLP_WORKERS`) with the same results as in turn.
"""

from __future__ import annotations

import time

import numpy as np

from coord.controllers.base import Command, StepInfo, register
from coord.controllers.cbf_mpc.dual import Piece, dual_distance
from coord.controllers.cbf_mpc.nlp import CBFMPCConfig, barrier_rhs, cached_problem, rhs_terms
from coord.controllers.cbf_mpc.pool import SolvePool, run_attempts, worker_count
from coord.controllers.cbf_mpc.sensing import Sensing
from coord.errors import CoordError
from coord.sim.convex_pieces import convex_pieces
from coord.sim.geometry import wrap_angle
from coord.sim.world import World

__all__ = ["CBFMPC", "CBFMPCConfig"]

_BAR_LO = np.array([0.0, 0.0, 0.0, -np.inf])  # an active barrier set's 4 rows: hd - rhs >= 0,
_BAR_HI = np.array([np.inf, 0.0, 0.0, 1.0])  # the two equalities, ||A^T lam||^2 <= 1


def _pieces(vertices_list: list[np.ndarray]) -> list[Piece]:
    return [Piece.from_vertices(v) for v in vertices_list]


@register("cbf_mpc", CBFMPCConfig, retired={
    "solver": "renamed nlp_solver",
    "dt": "removed: the Euler step is the simulation's control period (the scenario's dt)"})
class CBFMPC(Sensing):
    """Decentralized duality-based CBF-MPC: one NLP per robot, solved in turn each step."""

    def __init__(self, cfg: CBFMPCConfig):
        self.cfg = cfg
        self.pool: SolvePool | None = None

    @property
    def workers(self) -> int:
        """Solver processes of this episode (1: the robots' NLPs solved in turn here)."""
        return 1 if self.pool is None else self.pool.workers

    def close(self) -> None:
        """Stop the solver processes, if any."""
        if self.pool is not None:
            self.pool.close()
            self.pool = None

    def reset(self, world: World, rng: np.random.Generator) -> None:
        cfg = self.cfg
        t0 = time.perf_counter()
        self.pieces = [_pieces([poly.vertices] if poly.convex else convex_pieces(poly.to_shapely()))
                       for poly in world.polygons]
        self.walls = _pieces([v for poly, pose in world.walls
                              for v in convex_pieces(poly.to_shapely(pose))])
        self.user_piece = None  # the user: its disc as a circumscribed hexagon, body frame
        if world.user is not None:
            a = 2 * np.pi * (np.arange(6) + 0.5) / 6
            r = world.user.radius / np.cos(np.pi / 6)
            self.user_piece = Piece.from_vertices(r * np.column_stack([np.cos(a), np.sin(a)]))
        self.p_max = max(len(p) for p in self.pieces)
        k_slots = min(cfg.max_neighbors, world.n - 1) if cfg.barrier else 0
        self.k_slots = k_slots
        obstacles = self.walls + ([self.user_piece] if self.user_piece else [])
        n_slots = k_slots * self.p_max + (len(obstacles) if cfg.barrier else 0)
        m_max = max([q.m for ps in self.pieces for q in ps] + [q.m for q in obstacles])
        self.problems, self.built = [], 0
        self.pending_build = np.zeros(world.n)  # reported with each robot's first call
        for i, poly in enumerate(world.polygons):
            prob, new = cached_problem(cfg, self.pieces[i], poly.circumradius, n_slots, m_max)
            self.problems.append(prob)
            self.built += new
            self.pending_build[i] = prob.build_s if new else 0.0
        one = self.pieces[0][0]
        dual_distance(one, np.zeros(3), one, np.array([9.0, 0.0, 0.0]))  # loads the numba kernel
        self.build_s = time.perf_counter() - t0
        self.close()
        workers = worker_count(world.n)  # forked after the build: the workers inherit it
        self.pool = SolvePool(self.problems, workers) if workers > 1 else None
        self.slot_owner = [[-1] * k_slots for _ in range(world.n)]
        self.warm: list[dict | None] = [None] * world.n
        self.plan: list[np.ndarray] = [np.zeros((0, 3))] * world.n  # the unused inputs of
        # each robot's last feasible plan (`fallback = "tail"`)
        self.u_prev = np.zeros((world.n, 3))
        self.dt = 0.0  # the Euler step: the simulation's control period, from world.dt
        self.solve_s: list[float] = []
        self.record_args: list | None = None  # a list: every NLP's arguments are appended

    # --- one robot -------------------------------------------------------------------------
    def _guess(self, prob, i: int, pose: np.ndarray) -> tuple:
        """Initial guess (x0, lam_x, lam_g) and the guess's path x_1..x_N (n, 3): the previous
        solution shifted by one step, states rolled out from the current pose; cold: at rest."""
        warm = self.warm[i]
        if warm is not None:
            x0 = warm["x"][prob.shift_z]
            lam_x, lam_g = warm["lam_x"][prob.shift_z], warm["lam_g"][prob.shift_g]
        else:
            x0, lam_x, lam_g = np.zeros(prob.nz), np.zeros(prob.nz), np.zeros(prob.ng)
            x0[prob.w_idx] = 1.0
        u = x0[prob.u_idx]
        path = pose + self.dt * np.cumsum(u, axis=0)
        if prob.x_idx is not None:  # X_k = (x_k, u_{k-1}): the dynamics rows hold
            x0[prob.x_idx[0]] = np.concatenate([pose, self.u_prev[i]])
            x0[prob.x_idx[1:]] = np.hstack([path, u])
        return x0, lam_x, lam_g, path

    def _prepare(self, world: World, i: int, cache: dict) -> tuple[list, dict]:
        """Robot i's NLP arguments: its solve attempts [(solver kind, arguments)] and what
        `_finish` needs."""
        cfg, prob = self.cfg, self.problems[i]
        nc, mm = prob.nc, prob.m_max
        t_py = time.perf_counter()
        pose, target = world.poses[i], world.targets[i].copy()
        target[2] = pose[2] + float(wrap_angle(target[2] - pose[2]))
        par = np.zeros(prob.np_)
        par[:10] = [*pose, *target, *self.u_prev[i], self.dt]
        lbx, ubx = prob.lbx.copy(), prob.ubx.copy()
        vm, om = float(world.v_max[i]), float(world.omega_max[i])
        lbx[prob.u_idx], ubx[prob.u_idx] = [-vm, -vm, -om], [vm, vm, om]
        lbg, ubg = prob.lbg.copy(), prob.ubg.copy()
        ubg[prob.speed_rows] = vm * vm
        warm = self.warm[i]
        x0, lam_x, lam_g, path = self._guess(prob, i, pose)
        t_sel = time.perf_counter()
        slots = self._slots(world, i, cache)
        t_sel = time.perf_counter() - t_sel
        owners, near = [], []  # near (`plan_check`): (own piece, obstacle piece at k = 1, h0)
        predicted = cfg.dual_init == "predicted"
        w_hi = np.full(nc, np.inf)  # the largest omega_k <= 1 keeping the guess feasible
        gamma_k = cfg.gamma ** np.arange(1, nc + 1)
        own = self.pieces[i]
        for s, slot in enumerate(slots):
            owners.append(None if slot is None else slot[-1])
            if slot is None:  # fixed at zero, free rows: no multipliers
                lam_g[prob.slot_g[s]], lam_x[prob.slot_z[s]] = 0.0, 0.0
                continue
            piece, opose, ovel, h0, lam0, mu0, key = slot
            b0 = prob.slot_p0 + s * prob.slot_np
            gm = np.zeros((mm, 2))
            gv = np.ones(mm)
            gm[:piece.m], gv[:piece.m] = piece.A, piece.b
            par[b0:b0 + prob.slot_np] = np.concatenate([gm.ravel(), gv, opose, ovel, h0])
            fresh = warm is None or warm["owners"][s] != key
            if cfg.plan_check is not None:
                near += [(p, piece, opose + self.dt * ovel, h0[p]) for p in range(prob.npc)]
            for p in range(prob.npc):
                pos, neg = rhs_terms(np, h0[p], cfg.margin)
                for k in range(1, nc + 1):
                    ls, ms = prob.dual_index[s, p, k]
                    mp = ms[:piece.m]
                    ubx[ls] = np.inf
                    ubx[mp] = np.inf
                    r = prob.row_index[s, p, k]
                    lbg[r:r + 4], ubg[r:r + 4] = _BAR_LO, _BAR_HI
                    if fresh:
                        lam_x[ls], lam_x[ms], lam_g[r:r + 4] = 0.0, 0.0, 0.0
                    if predicted:  # the distance duals at the guess's step-k poses
                        d, lam, mu = dual_distance(own[p], path[k - 1], piece,
                                                   opose + k * self.dt * ovel)
                        base = gamma_k[k - 1] * pos
                        if base > 0:
                            gap = d - cfg.margin - gamma_k[k - 1] * neg
                            w_hi[k - 1] = min(w_hi[k - 1], max(gap, 0.0) / base)
                    elif fresh:  # the duals of the current distance
                        lam, mu = lam0[p], mu0[p]
                    else:
                        continue
                    x0[ls], x0[ms] = lam, 0.0
                    x0[mp] = mu
        if predicted:
            x0[prob.w_idx] = np.minimum(1.0, w_hi)
        x0 = np.clip(x0, lbx, ubx)
        self.last_args = {"x0": x0, "p": par, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if self.record_args is not None:
            self.record_args.append((i, {k: v.copy() for k, v in self.last_args.items()}))
        py_s = time.perf_counter() - t_py
        kinds = ["warm", "cold"] if warm is not None and "warm" in prob.solvers else ["cold"]
        attempts = [(kind, dict(self.last_args, lam_x0=lam_x, lam_g0=lam_g) if kind == "warm"
                     else self.last_args) for kind in kinds]
        return attempts, {"owners": owners, "python_s": py_s, "select_s": t_sel,
                          "near": near, "pose": pose}

    def _finish(self, i: int, res: dict, ctx: dict) -> tuple[np.ndarray, dict]:
        """Robot i's command and solver call from its solve result (`pool.run_attempts`)."""
        prob, owners = self.problems[i], ctx["owners"]
        out, solve_s = res["out"], res["solve_s"]
        self.solve_s.append(solve_s)
        call = {"robot": i, "status": out.status, "return_status": out.native,
                "success": out.ok, "build_s": self.pending_build[i], "solve_s": solve_s,
                "cpu_s": res["cpu_s"], "iterations": res["iterations"],
                "python_s": ctx["python_s"], "select_s": ctx["select_s"],
                "attempts": res["attempts"],
                "slots": sum(o is not None for o in owners), "slack": 0.0}
        self.pending_build[i] = 0.0
        if out.ok and self.cfg.plan_check is not None:
            call["violation"] = self._step_violation(i, out.x, ctx)
            if call["violation"] > self.cfg.plan_check:
                call["status"], call["success"] = "BARRIER_VIOLATED", False
        if not call["success"]:
            self.warm[i] = None
            self.slot_owner[i] = [-1] * self.k_slots
            plan = self.plan[i]
            if self.cfg.fallback == "tail" and len(plan):
                self.plan[i] = plan[1:]
                call["fallback"] = "tail"
                return plan[0].copy(), call
            call["fallback"] = "stop"
            return np.zeros(3), call
        z = out.x
        if any(o is not None for o in owners):  # how far the decay condition was relaxed
            call["slack"] = float(max(0.0, 1.0 - z[prob.w_idx].min()))
            call["soft_violation"] = float(z[prob.sigma_idx].max(initial=0.0))
        self.warm[i] = {"x": z, "lam_x": out.lam_x, "lam_g": out.lam_g, "owners": owners}
        self.plan[i] = z[prob.u_idx[1:]].copy()
        return z[prob.u_idx[0]].copy(), call

    def _step_violation(self, i: int, z: np.ndarray, ctx: dict) -> float:
        """How far plan z's first step breaks the barrier in the exact distance: the largest
        d_m + gamma (omega_1 pos + neg) - h(x_1) over the active slots (0 if none)."""
        cfg, prob = self.cfg, self.problems[i]
        x1 = ctx["pose"] + self.dt * z[prob.u_idx[0]]  # x_1 = x_0 + dt u_0
        w1, worst = float(z[prob.w_idx[0]]), 0.0
        for p, piece, opose, h0 in ctx["near"]:
            d = dual_distance(self.pieces[i][p], x1, piece, opose)[0]
            worst = max(worst, barrier_rhs(np, h0, cfg.margin, cfg.gamma, w1) - d)
        return float(worst)

    def command(self, world: World, t: float) -> Command:
        if not world.dt:
            raise CoordError("cbf_mpc needs the control period world.dt (coord.sim.simulate"
                             " sets it)", field="dt")
        self.dt = float(world.dt)
        info = StepInfo()
        out = np.zeros((world.n, 3))
        cache: dict = {}
        ctxs, results = [], {}
        for i in range(world.n):  # with a pool, robot i solves while i + 1 is assembled
            attempts, ctx = self._prepare(world, i, cache)
            ctxs.append(ctx)
            if self.pool is None:
                results[i] = run_attempts(self.problems[i], attempts)
            else:
                self.pool.submit(i, attempts)
        if self.pool is not None:
            results = self.pool.results()
        for i in range(world.n):
            out[i], call = self._finish(i, results[i], ctxs[i])
            info.solver_calls.append(call)
            info.fallbacks += not call["success"]
        self.u_prev = out.copy()
        return Command(out, info)
