"""VPFM-QP: VPFM whose rigid-body step (17) is a QP with speed limits and safety constraints.

Attraction, modulation and repulsion are VPFM's (eqs. 1-14). Each robot then solves

    min  ||W (A xi - b)||^2 + rho_1 s + rho_2 s^2   over xi = (vx, vy, omega), slack s >= 0
    s.t. ||(vx, vy)|| <= v_max            (a cone, or an inscribed K-gon without cones)
         |omega| <= omega_max
         n . (v + omega x (p_i - x_i)) + s >= n . v_k(p_k) - alpha (d - d_safe) / dt
                                          for every sensed neighbour (and wall) k,

the last being a discrete-time control barrier condition on h = d - d_safe: with d the FCL
distance between R_i and R_k, p_i, p_k their nearest points and n = (p_i - p_k) / d, the
nearest points may close their gap within one step dt by at most alpha (d - d_safe), i.e.
h_{t+1} >= (1 - alpha) h_t to first order. The neighbour's velocity v_k is taken as known
(its last command). Distances and nearest points come from the control-point rows (exact
for polygons, whose vertices are control points; checked against FCL in the tests); walls and
the user from the obstacle rows of `sense` (a control point against the obstacle's boundary,
the obstacle's velocity from `obstacle_point_velocity`), and the exact robot-user pair of
`user_pairs` (a disc can touch an edge between control points). The slack keeps every problem feasible; a robot whose solver fails stops.
With every constraint off the QP is the paper's least squares and reproduces `vpfm`.

Back-ends get the same QP in better-scaled variables x = T x' (`solvers.transform`; rows,
duals and the solution are unchanged, x is mapped back): `scale_slack` solves for rho_1 s
instead of s (the exact penalty rho_1 = 1000 otherwise sets OSQP's cost scaling: ~1900 ADMM
iterations instead of ~80-100; Clarabel 9.6 -> 9.0), and `whiten` whitens H's (vx, vy, omega)
block of the robots whose cond(H) exceeds `whiten_cond` (K-gon form only: the cone needs
(vx, vy) unmixed; OSQP 700-1000 -> ~300 iterations on those).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from coord.controllers.base import Command, StepInfo, register
from coord.controllers.ds.fields import wls_system
from coord.controllers.ds.vpfm import VPFM, VPFMConfig
from coord.sim.proximity import (
    Proximity,
    obstacle_point_velocity,
    point_pairs,
    sense,
    user_pairs,
)
from coord.sim.world import World, limit_speed

CONE_BACKENDS = ("clarabel", "cvxpy-clarabel")


@dataclass(frozen=True)
class VPFMQPConfig(VPFMConfig):
    solver: str = "clarabel"  # a back-end of `solvers.available()` (ADMM, osqp, needs many
    # iterations here: H is ill-conditioned when one control point dominates the weights)
    profile: Literal["default", "realtime", "high_accuracy"] = "default"
    speed_limit: bool = True  # ||(vx, vy)|| <= v_max inside the QP
    cone: Literal["auto", "soc", "kgon"] = "auto"  # auto: a cone where the back-end has cones
    kgon_sides: int = 16  # K of the inscribed K-gon standing in for the cone
    omega_limit: bool = True  # |omega| <= omega_max inside the QP
    safety: bool = True  # the discrete-time CBF rows
    alpha: float = 0.5  # CBF decay per step, h_{t+1} >= (1 - alpha) h_t
    d_safe: float = 0.02  # CBF margin [m]
    slack_linear: float = 1000.0  # rho_1 s: an exact penalty (the weights W have max 1 per robot)
    slack_quadratic: float = 1.0  # rho_2 s^2, for strict convexity
    scale_slack: bool = True  # the back-end solves for rho_1 s, not s (module docstring)
    whiten: bool = True  # whiten ill-conditioned H (K-gon form only; module docstring)
    whiten_cond: float = 100.0  # ... where cond(H) exceeds this
    max_rows: int = 12  # safety rows per robot: its nearest point pairs
    prune_rows: bool = True  # leave out safety rows implied by the speed limits (the same
    # feasible set; with both limits on); the robots of a step pad to one row count with
    # always-true rows 0 >= -1, so back-ends see one problem structure per step
    reciprocal: bool = False  # True: each robot takes half the decay budget, alpha h / (2 dt),
    # and ignores the neighbour's velocity (both sides run the same constraint)

    def check(self):
        yield from super().check()
        import solvers

        if self.solver not in solvers.available():
            yield "solver", (f"unknown back-end {self.solver!r} "
                             f"(available: {', '.join(solvers.available())})")
        if self.cone == "soc" and self.solver not in CONE_BACKENDS:
            yield "cone", f"{self.solver} has no cones (use cone = 'kgon' or 'auto')"
        if self.kgon_sides < 3:
            yield "kgon_sides", f"must be at least 3, got {self.kgon_sides}"
        if not 0 < self.alpha <= 1:
            yield "alpha", f"must lie in (0, 1], got {self.alpha}"
        if self.d_safe < 0:
            yield "d_safe", f"must be non-negative, got {self.d_safe}"
        if not (self.slack_linear > 0 and self.slack_quadratic > 0):
            yield "slack_linear", "slack_linear and slack_quadratic must be positive"
        if self.max_rows < 1:
            yield "max_rows", f"must be at least 1, got {self.max_rows}"


@register("vpfm_qp", VPFMQPConfig)
class VPFMQP(VPFM):
    """VPFM with its fusion step solved as one small QP per robot by a `solvers` back-end."""

    def start(self, world: World) -> None:
        import solvers

        super().start(world)
        if not hasattr(self, "solver"):  # built once per episode, updated every step
            self._cache: dict = {}
            self.last_map: np.ndarray | None = None
            self.solver = solvers.make_solver(self.cfg.solver, self.cfg.profile)

    def problems(self, world: World, cone: bool = True) -> list:
        """Every robot's QP at the current state, the speed limit as a cone or (cone=False)
        the inscribed K-gon. All robots of a step share one shape: as many safety rows as the
        robot that needs most (0..max_rows), padded with always-true rows, so a back-end meets
        at most max_rows + 1 shapes and updates its cached solvers instead of rebuilding them."""
        import solvers

        prox = sense(world)
        xdot, weight = self.point_velocities(world, prox)  # (1)-(14)
        h, g = wls_system(prox.points, world.control_owner, world.poses[:, :2], xdot, weight,
                          world.n)  # (15)-(18): the least squares as 0.5 x'(2H)x - (2g)'x
        nv = self.n_vars
        p = np.zeros((world.n, nv, nv))
        p[:, :3, :3] = 2.0 * h
        q = np.zeros((world.n, nv))
        q[:, :3] = -2.0 * g
        if self.cfg.safety:
            p[:, 3, 3] = 2.0 * self.cfg.slack_quadratic
            q[:, 3] = self.cfg.slack_linear
        a, lo, hi = self.template(world, cone)
        if self.cfg.safety:
            safety = self.safety_rows(world, prox)
            k_max = max((len(rows) for rows in safety), default=0)
            keep = np.r_[0:k_max, self.cfg.max_rows:a.shape[1]]  # the step's safety rows
            a, lo, hi = a[:, keep], lo[:, keep], hi[:, keep]  # (fancy indexing: copies)
            for i, rows in enumerate(safety):  # template rows 0..k-1
                a[i, :len(rows)] = rows[:, :4]
                lo[i, :len(rows)] = rows[:, 4]
                lo[i, len(rows):k_max] = -1.0  # 0 >= -1: one structure for the step's robots
        else:
            lo = lo.copy()
        self.last_map = self.variable_map(p, cone)
        if self.last_map is not None:  # x = T x' (solvers.transform): rows, cones unchanged
            p, q, a = solvers.transform_arrays(self.last_map, p, q, a)
        cones = [(solvers.SOC((0, 1), float(v)),) if cone and self.cfg.speed_limit else ()
                 for v in world.v_max]
        if a.shape[1] == 0:
            return [solvers.QP.trusted(p[i], q[i], cones=cones[i]) for i in range(world.n)]
        return [solvers.QP.trusted(p[i], q[i], a[i], lo[i], hi[i], cones[i])
                for i in range(world.n)]

    @property
    def n_vars(self) -> int:
        return 4 if self.cfg.safety else 3

    def variable_map(self, p: np.ndarray, cone: bool) -> np.ndarray | None:
        """Per robot ``T`` (N, n, n) of the QPs' variables, x = T x', for the Hessians ``p``
        (None: the identity): the slack as rho_1 s, whitened ill-conditioned (vx, vy, omega)."""
        import solvers

        cfg, T = self.cfg, None
        if cfg.safety and cfg.scale_slack:
            d = np.ones(self.n_vars)
            d[3] = 1.0 / cfg.slack_linear
            T = np.broadcast_to(solvers.diagonal(d), p.shape)
        if cfg.whiten and not cone:
            W = solvers.whitening(p, (0, 1, 2), cfg.whiten_cond)  # disjoint from the slack
            T = W if T is None else W @ T
        return T

    def template(self, world: World, cone: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The constant rows of every robot's QP, (N, m, n) and bounds (N, m): first the
        safety rows (inactive), then s >= 0, |omega| <= omega_max, and the K-gon."""
        key = ("template", cone)
        if key in self._cache:
            return self._cache[key]
        import solvers

        cfg, nv, n = self.cfg, self.n_vars, world.n
        blocks_a, blocks_lo, blocks_hi = [], [], []
        if cfg.safety:
            m = cfg.max_rows
            blocks_a.append(np.zeros((n, m, nv)))
            blocks_lo.append(np.full((n, m), -np.inf))
            blocks_hi.append(np.full((n, m), np.inf))
            blocks_a.append(np.broadcast_to(np.eye(nv)[3], (n, 1, nv)))  # s >= 0
            blocks_lo.append(np.zeros((n, 1)))
            blocks_hi.append(np.full((n, 1), np.inf))
        if cfg.omega_limit:
            blocks_a.append(np.broadcast_to(np.eye(nv)[2], (n, 1, nv)))
            blocks_lo.append(-world.omega_max[:, None])
            blocks_hi.append(world.omega_max[:, None])
        if cfg.speed_limit and not cone:
            kg = [solvers.inscribed_kgon_rows((0, 1), float(v), cfg.kgon_sides, nv)
                  for v in world.v_max]
            blocks_a.append(np.stack([k[0] for k in kg]))
            blocks_lo.append(np.stack([k[1] for k in kg]))
            blocks_hi.append(np.stack([k[2] for k in kg]))
        if not blocks_a:
            out = (np.zeros((n, 0, nv)), np.zeros((n, 0)), np.zeros((n, 0)))
        else:
            out = (np.concatenate(blocks_a, 1), np.concatenate(blocks_lo, 1),
                   np.concatenate(blocks_hi, 1))
        self._cache[key] = out
        return out

    def command(self, world: World, t: float) -> Command:
        qps = self.problems(world, cone=self.uses_cone)
        solutions = self.solver.solve_batch(qps)
        xi = np.zeros((world.n, 3))
        calls: list[dict[str, Any]] = []
        fallbacks = 0
        T = self.last_map
        for i, sol in enumerate(solutions):
            x = None if not sol.status.ok else sol.x if T is None else T[i] @ sol.x
            if x is not None:
                xi[i] = x[:3]
            else:
                fallbacks += 1  # the safe command: stop
            slack = float(x[3]) if x is not None and len(x) > 3 else 0.0
            calls.append({"robot": i, "status": sol.status.name, "build_s": sol.build_time_s,
                          "solve_s": sol.solve_time_s, "iterations": sol.iterations,
                          "slack": slack})
        xi = self.finish(world, limit_speed(xi, world.v_max, world.omega_max))
        return Command(xi, StepInfo(solver_calls=calls, fallbacks=fallbacks))

    @property
    def uses_cone(self) -> bool:
        return self.cfg.cone == "soc" or (self.cfg.cone == "auto"
                                          and self.cfg.solver in CONE_BACKENDS)

    def safety_rows(self, world: World, prox: Proximity) -> list[np.ndarray]:
        """Per robot, the CBF rows [a (4,), lower bound] of its `max_rows` nearest point pairs
        (`point_pairs`: its control points against sensed neighbours and theirs against it,
        the nearest pair of each neighbour among them) and its obstacle rows (walls, the user)."""
        out = [np.empty((0, 5)) for _ in range(world.n)]
        if not self.cfg.safety:
            return out
        if world.dt is None:
            raise ValueError("vpfm_qp's safety rows need world.dt (set by the simulation)")
        i, k, d, p_i, p_k = point_pairs(prox)
        v_k, p_ref = world.velocities[k], world.poses[k, :2]
        obst = np.flatnonzero(prox.neighbor >= prox.n_robots)
        if len(obst):  # walls and the user: rows from the obstacle rows of `sense`
            j = prox.neighbor[obst] - prox.n_robots
            c = prox.closest[obst]
            v_o = np.zeros((len(obst), 3))
            for o in np.unique(j):
                v_o[j == o, :2] = obstacle_point_velocity(world, int(o), c[j == o])
            i, d = np.r_[i, prox.robot[obst]], np.r_[d, prox.distance[obst]]
            p_i, p_k = np.vstack([p_i, prox.points[prox.point[obst]]]), np.vstack([p_k, c])
            v_k, p_ref = np.vstack([v_k, v_o]), np.vstack([p_ref, c])  # no rotation about c
        u_i, u_d, u_p, u_q, u_n = user_pairs(world)  # exact robot-disc pairs (edge contact)
        if len(u_i):
            i, d = np.r_[i, u_i], np.r_[d, u_d]
            p_i, p_k = np.vstack([p_i, u_p]), np.vstack([p_k, u_q])
            v_u = np.zeros((len(u_i), 3))
            v_u[:, :2] = world.user.velocity
            v_k, p_ref = np.vstack([v_k, v_u]), np.vstack([p_ref, u_q])
        n = (p_i - p_k) / np.maximum(d, 1e-12)[:, None]
        if len(obst):  # outward, also for a signed user d
            n[len(n) - len(obst) - len(u_i):len(n) - len(u_i)] = prox.normal[obst]
        if len(u_i):
            n[len(n) - len(u_i):] = u_n
        r = p_i - world.poses[i, :2]
        v_pk = v_k[:, :2] + v_k[:, 2:3] * np.stack([-(p_k - p_ref)[:, 1], (p_k - p_ref)[:, 0]], 1)
        decay = self.cfg.alpha * (d - self.cfg.d_safe) / world.dt
        lower = -0.5 * decay if self.cfg.reciprocal else np.einsum("ij,ij->i", n, v_pk) - decay
        rows = np.column_stack([n, n[:, 1] * r[:, 0] - n[:, 0] * r[:, 1], np.ones(len(d)),
                                lower])
        order = np.argsort(i + d / (d.max(initial=0.0) + 1.0), kind="stable")  # by robot, nearest
        # first (d scaled into [0, 1): one argsort instead of a lexsort)
        rows, owner = rows[order], i[order]
        bounds = np.searchsorted(owner, np.arange(world.n + 1))
        keep = np.arange(len(owner)) - bounds[owner] < self.cfg.max_rows  # the nearest
        if self.cfg.prune_rows and self.cfg.speed_limit and self.cfg.omega_limit:
            # a row whose bound is below its smallest value over ||v|| <= v_max (or the
            # inscribed K-gon), |omega| <= omega_max, s >= 0 holds for every such command
            worst = -(world.v_max[owner] * np.hypot(rows[:, 0], rows[:, 1])
                      + world.omega_max[owner] * np.abs(rows[:, 2]))
            keep &= rows[:, 4] > worst
        rows, owner = rows[keep], owner[keep]
        bounds = np.searchsorted(owner, np.arange(world.n + 1))
        return [rows[bounds[r]:bounds[r + 1]] for r in range(world.n)]
