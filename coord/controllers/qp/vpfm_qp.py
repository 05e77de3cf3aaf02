"""VPFM-QP: VPFM whose rigid-body step (17) is a QP with the constraints of a list of blocks.

Attraction, modulation and repulsion are VPFM's (eqs. 1-14). Each robot then solves

    min  ||W (A xi - b)||^2 + sum over slacks (rho_1 s + rho_2 s^2)
    over xi = (vx, vy, omega) and the blocks' slacks s >= 0,
    s.t. the rows of every block in `constraints` (`coord.controllers.qp.constraints`; each
         block's module states its rows), by default
         `robots`  n . (v + omega x (p_i - x_i)) + s >= n . v_k(p_k) - alpha (d - d_safe) / dt,
         `omega`   |omega| <= omega_max,
         `speed`   ||(vx, vy)|| <= v_max (a cone, or an inscribed K-gon without cones),

`robots` being a discrete-time control barrier condition on h = d - d_safe per nearest point
pair (h_{t+1} >= (1 - alpha) h_t to first order); other blocks: `accel` (the world's
acceleration limits), `wheels` (an omni-wheel base's wheel speeds), `walls`, `user`,
`user_lane` (leave the user's lane ahead sideways), `workspace`. The slack keeps every problem feasible; a robot whose solver fails stops.
With no blocks the QP is the paper's least squares and reproduces `vpfm`.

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
from coord.controllers.qp import constraints as blocks_
from coord.controllers.qp.assembly import assemble, block_rows, layout
from coord.errors import CoordError
from coord.sim.proximity import sense
from coord.sim.world import World, limit_speed

CONE_BACKENDS = ("clarabel", "cvxpy-clarabel")
DEFAULT_CONSTRAINTS = ("robots", "walls", "user", "omega", "speed")
_BLOCK_KEY = "a key of each barrier block, e.g. constraints = [{{name = \"robots\", {0} = ...}}, ...]"
RETIRED = {  # VPFM-QP's keys from before its QP was built of constraint blocks
    "speed_limit": "leave \"speed\" out of constraints (false) or list it (true)",
    "omega_limit": "leave \"omega\" out of constraints (false) or list it (true)",
    "safety": "leave \"robots\", \"walls\", \"user\" out of constraints (false)",
    "alpha": _BLOCK_KEY.format("alpha"), "d_safe": _BLOCK_KEY.format("d_safe"),
    "max_rows": _BLOCK_KEY.format("max_rows"),
    "reciprocal": "a key of the robots block: {name = \"robots\", reciprocal = true}",
    "profile": "renamed accuracy",
}


@dataclass(frozen=True)
class VPFMQPConfig(VPFMConfig):
    solver: str = "clarabel"  # a back-end of `solvers.available()` (ADMM, osqp, needs many
    # iterations here: H is ill-conditioned when one control point dominates the weights)
    # `solvers` settings; "lean": default without Clarabel's iterative refinement (faster)
    accuracy: Literal["default", "realtime", "high_accuracy", "lean"] = "default"
    # the QP's blocks (`coord methods` lists them), each a name or {name = "...", keys...}
    constraints: tuple[str | dict[str, Any], ...] = DEFAULT_CONSTRAINTS
    cone: Literal["auto", "soc", "kgon"] = "auto"  # auto: a cone where the back-end has cones
    kgon_sides: int = 16  # K of the inscribed K-gon standing in for a disc
    slack_linear: float = 1000.0  # rho_1 s: an exact penalty (the weights W have max 1 per robot)
    slack_quadratic: float = 1.0  # rho_2 s^2, for strict convexity
    scale_slack: bool = True  # the back-end solves for rho_1 s, not s (module docstring)
    whiten: bool = True  # whiten ill-conditioned H (K-gon form only; module docstring)
    whiten_cond: float = 100.0  # ... where cond(H) exceeds this
    prune_rows: bool = True  # leave out barrier rows implied by the speed and omega limits
    # (the same feasible set; with both limits on)

    def check(self):
        yield from super().check()
        import solvers

        if self.solver not in solvers.available():
            yield "solver", (f"unknown back-end {self.solver!r} "
                             f"(available: {', '.join(solvers.available())})")
        if self.accuracy == "lean" and self.solver != "clarabel":
            yield "accuracy", f"'lean' turns off Clarabel's iterative refinement; {self.solver} has none"
        if self.cone == "soc" and self.solver not in CONE_BACKENDS:
            yield "cone", f"{self.solver} has no cones (use cone = 'kgon' or 'auto')"
        if self.solver == "lstsq" and self.constraints:
            yield "solver", ("lstsq solves unconstrained problems only: set constraints = [] "
                             "or choose a back-end with constraints")
        if not 3 <= self.kgon_sides <= 1024:
            yield "kgon_sides", f"must lie in [3, 1024], got {self.kgon_sides}"
        if not (self.slack_linear > 0 and self.slack_quadratic > 0):
            yield "slack_linear", "slack_linear and slack_quadratic must be positive"
        try:
            blocks_.make_blocks(self.constraints)
        except CoordError as err:
            yield err.field or "constraints", err.problem

    def check_scenario(self, scenario):
        """(field, problem) of blocks that cannot work on `scenario` (e.g. wheels too slow)."""
        for entry in self.constraints:
            name, cfg = blocks_.parse_entry(entry)
            for key, problem in getattr(cfg, "scenario_problems", lambda sc: ())(scenario):
                yield f"constraints.{name}.{key}", problem


@register("vpfm_qp", VPFMQPConfig, retired=RETIRED)
class VPFMQP(VPFM):
    """VPFM with its fusion step solved as one small QP per robot by a `solvers` back-end."""

    def __init__(self, cfg: VPFMQPConfig):
        super().__init__(cfg)
        self.blocks = blocks_.make_blocks(cfg.constraints)
        self.layout = layout(self.blocks)
        self._scaling: dict[tuple, np.ndarray] = {}  # `variable_map`'s slack scaling by shape

    def start(self, world: World) -> None:
        import solvers

        super().start(world)
        for b in self.blocks:
            b.start(world)
        if not hasattr(self, "solver"):  # built once per episode, updated every step
            self.last_map: np.ndarray | None = None
            self.solver = solvers.make_solver(self.cfg.solver, self.cfg.accuracy)

    @property
    def n_vars(self) -> int:
        return len(self.layout.names)

    def problems(self, world: World, cone: bool = True) -> list:
        """Every robot's QP at the current state, a disc as a cone or (cone=False) the
        inscribed K-gon (`coord.controllers.qp.assembly` stacks the blocks' rows)."""
        return self.stack(world, cone).qps()

    def stack(self, world: World, cone: bool = True):
        """The robots' QPs of `problems` as one `solvers.stack.Stack` of arrays."""
        import solvers
        from solvers.stack import Stack

        prox = sense(world, self.row_buffers)
        xdot, weight = self.point_velocities(world, prox)  # (1)-(14)
        h, g = wls_system(prox.points, world.control_owner, world.poses[:, :2], xdot, weight,
                          world.n)  # (15)-(18): the least squares as 0.5 x'(2H)x - (2g)'x
        nv, lay = self.n_vars, self.layout.index
        p = np.zeros((world.n, nv, nv))
        p[:, :3, :3] = 2.0 * h
        q = np.zeros((world.n, nv))
        q[:, :3] = -2.0 * g
        for name in self.layout.slacks:
            p[:, lay[name], lay[name]] = 2.0 * self.cfg.slack_quadratic
            q[:, lay[name]] = self.cfg.slack_linear
        ctx = blocks_.Context(world, prox, lay, nv, cone, self.cfg.kgon_sides)
        a, lo, hi, cones = assemble(self.blocks, ctx, self.cfg.prune_rows)
        self.last_map = self.variable_map(p, cone)
        if self.last_map is not None:  # x = T x' (solvers.transform): rows, cones unchanged
            p, q, a = solvers.transform_arrays(self.last_map, p, q, a)
        if a.shape[1] == 0:
            return Stack(p, q, cones=cones)
        return Stack(p, q, a, lo, hi, cones)

    def variable_map(self, p: np.ndarray, cone: bool) -> np.ndarray | None:
        """Per robot ``T`` (N, n, n) of the QPs' variables, x = T x', for the Hessians ``p``
        (None: the identity): the slacks as rho_1 s, whitened ill-conditioned (vx, vy, omega)."""
        import solvers

        cfg, T, lay = self.cfg, None, self.layout.index
        if self.layout.slacks and cfg.scale_slack:
            T = self._scaling.get(p.shape)
            if T is None:  # one read-only map for every step of this shape
                d = np.ones(self.n_vars)
                for name in self.layout.slacks:
                    d[lay[name]] = 1.0 / cfg.slack_linear
                T = self._scaling[p.shape] = np.broadcast_to(solvers.diagonal(d), p.shape)
        if cfg.whiten and not cone:
            W = solvers.whitening(p, (0, 1, 2), cfg.whiten_cond)  # disjoint from the slacks
            T = W if T is None else W @ T
        return T

    def command(self, world: World, t: float) -> Command:
        from solvers.transform import restore_many

        res = self.solver.solve_stack_result(self.stack(world, cone=self.uses_cone))
        x = restore_many(self.last_map, res.x)  # x = T x'
        xi = np.where(res.ok[:, None], x[:, :3], 0.0)  # a robot whose solve failed: stop
        slack_at = [self.layout.index[s] for s in self.layout.slacks]
        slack = (np.where(res.ok, x[:, slack_at].max(1), 0.0) if slack_at
                 else np.zeros(world.n)).tolist()
        calls = [{"robot": i, "status": st, "build_s": b, "solve_s": so, "iterations": it,
                  "slack": sl}
                 for i, (st, b, so, it, sl) in enumerate(zip(
                     res.status, res.build_time_s, res.solve_time_s, res.iterations, slack))]
        xi = self.finish(world, limit_speed(xi, world.v_max, world.omega_max))
        return Command(xi, StepInfo(solver_calls=calls, fallbacks=int((~res.ok).sum())))

    @property
    def uses_cone(self) -> bool:
        return self.cfg.cone == "soc" or (self.cfg.cone == "auto"
                                          and self.cfg.solver in CONE_BACKENDS)

    def barrier_rows(self, world: World, prox) -> list[np.ndarray]:
        """Per robot, the barrier blocks' rows [a (n_vars,), lower bound] after pruning (as the
        QP gets them, before padding), for tests and diagnostics."""
        ctx = blocks_.Context(world, prox, self.layout.index, self.n_vars, self.uses_cone,
                              self.cfg.kgon_sides)
        out = [np.empty((0, self.n_vars + 1)) for _ in range(world.n)]
        for rows in block_rows(self.blocks, ctx, self.cfg.prune_rows):
            if isinstance(rows, blocks_.Barrier):
                for i in range(world.n):
                    sel = rows.owner == i
                    out[i] = np.vstack([out[i], np.column_stack([rows.a[sel], rows.lo[sel]])])
        return out
