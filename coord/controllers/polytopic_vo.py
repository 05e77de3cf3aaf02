"""Polytopic VO, the VPFM paper's baseline (Huang, Zeng, Chi, Sreenath, Liu, Su, "Velocity Obstacle
for Polytopic Collision Avoidance for Distributed Multi-Robot Systems", RA-L 8(6) 2023, 2304.07954).

Robot A and a sensed neighbour B (circumscribed discs within A's r_sen) give the truncated VO
of their current (convex hulls of) shapes, inflated by the margin m (`vo_geometry`).
Candidate v maps to w = s (v - p): VO p = v_B, s = 1; RVO p = (v_A + v_B) / 2, s = 2; HRVO p =
the hybrid apex, s = 1. A pair within the margin (cone > pi) blocks the approaching w (w . q > 0,
q MD's nearest point): the authors' half-plane. Candidates: `plan_velocities`. Rotation is not
in the VO (omega steers to the target heading); `rotation_sweep` adds r |omega| dt of both
robots to m.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from coord.controllers.base import Command, StepInfo, register
from coord.controllers.vo_geometry import convex_hull, plan_velocities
from coord.sim.geometry import candidate_pairs, transform, transform_many, wrap_angle
from coord.sim.proximity import sense
from coord.sim.world import World

_APEX = {"vo": 0, "rvo": 1, "hrvo": 2}
USER_SIDES = 12  # the user's disc as a circumscribed regular polygon (the VO needs vertices)
_DT0 = 0.1  # control period [s] until world.dt or two calls' t give it


@dataclass(frozen=True)
class PolytopicVOConfig:
    """Polytopic VO parameters (authors' code: RVO apex, 0.05 m/s grid, penalty factor 10)."""

    apex: Literal["vo", "rvo", "hrvo"] = "rvo"  # authors' multi-robot examples and default
    horizon_s: float = 10.0  # H [s]: later collisions allowed (ours; authors: no truncation)
    safe_margin_m: float = 0.15  # required clearance between boundaries [m] (authors: 0.15)
    grid_step: float = 0.05  # candidate grid step [m/s] (authors' code)
    accel_max: float = 5.0  # [m/s^2]; box +-accel_max*dt (authors: +-0.5 m/s per 0.1 s step)
    penalty_weight: float = 10.0  # weight of 1 / t_c when no candidate is free (authors' code)
    gain: float = 1.0  # v_des = gain * (target - position), saturated at v_max [1/s]
    omega_gain: float = 1.0  # omega = omega_gain * heading error, clipped to omega_max [1/s]
    static_neighbor_vo: bool = True  # a neighbour at rest gets the VO apex (authors' code)
    rotation_sweep: bool = False  # add r |omega| dt of both robots to the margin

    def check(self):
        for name in ("horizon_s", "grid_step", "accel_max", "gain", "safe_margin_m",
                     "penalty_weight", "omega_gain"):
            v, strict = getattr(self, name), name in ("horizon_s", "grid_step", "accel_max", "gain")
            if not (v > 0 if strict else v >= 0):
                yield name, f"must be {'positive' if strict else 'non-negative'}, got {v}"


@register("polytopic_vo", PolytopicVOConfig)
class PolytopicVO:
    """Each robot: VO per sensed neighbour from poses, shapes, last-step velocities; grid search."""

    def __init__(self, cfg: PolytopicVOConfig):
        self.cfg = cfg

    def reset(self, world: World, rng: np.random.Generator) -> None:
        hulls = [convex_hull(p.vertices) for p in world.polygons]  # body frame, padded by vertex 0
        self.nv, m = np.array([len(h) for h in hulls], dtype=np.int64), max(map(len, hulls))
        self.body = np.stack([np.vstack([h, np.repeat(h[:1], m - len(h), 0)]) for h in hulls])
        self.radius = np.array([p.circumradius for p in world.polygons])
        self.owner = np.repeat(np.arange(world.n), self.body.shape[1])
        self._t_last, self.dt = None, _DT0
        self.command(world, 0.0)  # warm-up: loads the compiled kernels outside the timed loop
        self._t_last, self.dt = None, _DT0

    def command(self, world: World, t: float) -> Command:
        cfg = self.cfg
        if getattr(world, "dt", None) or (self._t_last is not None and t > self._t_last + 1e-12):
            self.dt = getattr(world, "dt", None) or t - self._t_last  # world.dt if the sim sets it
        self._t_last, pose = t, world.poses
        verts = transform_many(self.body.reshape(-1, 2), self.owner, pose).reshape(self.body.shape)
        err = world.targets[:, :2] - pose[:, :2]
        vdes = world.saturate(np.column_stack([cfg.gain * err, np.zeros(world.n)]))[:, :2]
        omega = np.clip(cfg.omega_gain * wrap_angle(world.targets[:, 2] - pose[:, 2]),
                        -world.omega_max, world.omega_max)
        i, k = candidate_pairs(pose[:, :2], world.sensing_radius.max() + 2 * self.radius.max())
        dist = np.hypot(*(pose[i, :2] - pose[k, :2]).T)
        keep = dist <= world.sensing_radius[i] + self.radius[i] + self.radius[k]
        i, k = i[keep], k[keep].astype(np.int64)
        vel, nv = world.velocities[:, :2], self.nv
        if world.n_obstacles:
            verts, nv, vel, i, k = self._obstacles(world, verts, i, k)
        start = np.searchsorted(i, np.arange(world.n + 1)).astype(np.int64)
        margin = np.full(len(i), cfg.safe_margin_m)
        if cfg.rotation_sweep:
            spin = np.r_[self.radius * self.dt, np.zeros(len(nv) - world.n)]
            w_k = np.r_[world.velocities[:, 2], np.zeros(len(nv) - world.n)]
            margin += spin[i] * np.abs(omega[i]) + spin[k] * np.abs(w_k[k])
        out, penal = np.zeros((world.n, 2)), np.zeros(world.n, dtype=np.bool_)
        plan_velocities(verts, nv, np.ascontiguousarray(vel), np.ascontiguousarray(vdes),
                        np.ascontiguousarray(world.v_max, dtype=float), start, k, margin,
                        _APEX[cfg.apex], cfg.static_neighbor_vo, cfg.horizon_s,
                        cfg.accel_max * self.dt, cfg.grid_step, cfg.penalty_weight, out, penal)
        return Command(np.column_stack([out, omega]), StepInfo(fallbacks=int(penal.sum())))

    def _obstacles(self, world: World, verts: np.ndarray, i: np.ndarray, k: np.ndarray):
        """Walls (static polygons) and the user (a moving, non-reactive obstacle: the VO apex at
        its velocity, its disc as the circumscribed `USER_SIDES`-gon) appended as bodies
        n + j; pairs from the obstacle rows of `sense` (j within r_sen of some control point)."""
        bodies = [transform(p.vertices, np.asarray(q, float)) for p, q in world.walls]
        vel = [np.zeros(2)] * len(bodies)
        if world.user is not None:
            a = 2 * np.pi * (np.arange(USER_SIDES) + 0.5) / USER_SIDES
            r = world.user.radius / np.cos(np.pi / USER_SIDES)
            bodies.append(np.asarray(world.user.position) + r * np.column_stack([np.cos(a),
                                                                                np.sin(a)]))
            vel.append(np.asarray(world.user.velocity, float))
        bodies = [convex_hull(b) for b in bodies]
        m = max(verts.shape[1], max(len(b) for b in bodies))
        pad = lambda v: np.vstack([v, np.repeat(v[:1], m - len(v), 0)])
        allv = np.stack([pad(v) for v in verts] + [pad(b) for b in bodies])
        nv = np.r_[self.nv, [len(b) for b in bodies]].astype(np.int64)
        prox = sense(world)
        obst = prox.neighbor >= world.n
        pairs = np.unique(np.column_stack([prox.robot[obst], prox.neighbor[obst]]), axis=0)
        i2, k2 = np.r_[i, pairs[:, 0]], np.r_[k, pairs[:, 1]].astype(np.int64)
        order = np.lexsort((k2, i2))
        velocity = np.vstack([world.velocities[:, :2], *vel])
        return allv, nv, velocity, i2[order], k2[order]
