"""One episode: the step loop, termination rules (paper Sec. IV-A) and per-step timing.

All robots are commanded from the same state and moved together (Euler). After each step,
an overlap found by FCL ends the run as a collision; the run converges when every robot is
within the tolerances of its target; a run not converged at T_max is a deadlock. The
controller's time is measured apart from the simulator's.

Worlds with walls or a user (the assistive scenarios) also record what a collision was with
(`collided_with`: "robot", "wall", "user" or None) and, with a user, the smallest clearance
between any robot and the user (`user_clearance_min_m`, FCL). The world's processes
(`coord.sim.process`) move the attractors before each command, add disturbances to the step,
walk the user after it, and must all be done for the run to converge.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coord.sim import record as records
from coord.sim.collision import TOUCH_TOL, CollisionWorld
from coord.sim.protocol import Controller
from coord.sim.world import World


@dataclass
class Episode:
    """The record of one run, and optionally its trajectory of poses (T + 1, N, 3)."""

    record: dict[str, Any]
    world: World
    start: np.ndarray
    trajectory: np.ndarray | None = None
    targets: np.ndarray | None = None   # (T + 1, N, 3) targets, with the trajectory
    user: np.ndarray | None = None      # (T + 1, 2) the user's centre, with the trajectory
    contact: tuple[str, int, int] | None = None  # (kind, robot, other) of the collision
    controller_seconds: np.ndarray | None = None  # (T,) the controller's time of each step
    step_seconds: np.ndarray | None = None  # (T,) each whole step's (record["step_s"])
    solver_calls: list[dict[str, Any]] = field(default_factory=list)  # as the controller
    # reported them (record["solver"] is their summary)


def simulate(world: World, controller: Controller, dt: float, steps: int, *,
             keep_trajectory: bool = False) -> Episode:
    """Step `world` under `controller` (already reset) until collision, convergence or
    `steps` steps (deadlock)."""
    user = world.user
    collisions = CollisionWorld(world.polygons, walls=world.walls or None,
                                user_radius=None if user is None else user.radius)
    collisions.set_poses(world.poses, None if user is None else user.position)
    procs = list(world.processes)
    start = world.poses.copy()
    path = np.zeros(world.n)
    arrival = np.full(world.n, -1, dtype=np.int64)
    ctrl_s: list[float] = []
    step_s: list[float] = []  # the whole step: sense, command, limits, collision, record
    traj = [start.copy()] if keep_trajectory else None
    targets = [world.targets.copy()] if keep_trajectory else None
    user_path = [np.array(user.position, float)] if keep_trajectory and user else None
    min_clear = collisions.min_distance()
    user_clear = collisions.min_user_distance() if user else None
    fallbacks = 0
    failed: list[set[int]] = []  # per step, the robots whose solver call failed
    calls: list[dict[str, Any]] = list(getattr(controller, "warmup_calls", []))
    world.dt = dt
    outcome, done, contact = "deadlock", 0, None
    excess: list[np.ndarray] = []  # per step, how much the world's limits changed each command
    for step in range(steps):
        t = step * dt
        t_step = time.perf_counter()
        for proc in procs:
            proc.before_command(world, t)
        t0 = time.perf_counter()
        cmd = controller.command(world, t)
        ctrl_s.append(time.perf_counter() - t0)
        fallbacks += cmd.info.fallbacks
        calls.extend(cmd.info.solver_calls)
        failed.append({c["robot"] for c in cmd.info.solver_calls
                       if "robot" in c and not c.get("success", True)})
        external, hold = _disturbances(procs, world, t)
        path += world.step(cmd.velocities, dt, external, hold)
        excess.append(world.last_limit_excess)
        for proc in procs:
            proc.after_step(world, t + dt)
        done = step + 1
        if traj is not None:
            traj.append(world.poses.copy())
            targets.append(world.targets.copy())
            if user_path is not None:
                user_path.append(np.array(user.position, float))
        collisions.set_poses(world.poses, None if user is None else user.position)
        clearance = collisions.min_distance()  # <= TOUCH_TOL exactly when any_collision()
        if user is not None:
            user_clear = min(user_clear, collisions.min_user_distance())
        if clearance <= TOUCH_TOL:
            outcome, min_clear = "collision", 0.0
            found = collisions.colliding_pairs()
            contact = (found[0].kind, found[0].a, found[0].b) if found else ("robot", -1, -1)
            step_s.append(time.perf_counter() - t_step)
            break
        min_clear = min(min_clear, clearance)
        now = world.converged()
        arrival[(arrival < 0) & now] = step
        finished = now.all() and all(proc.done(world) for proc in procs)
        step_s.append(time.perf_counter() - t_step)
        if finished:
            outcome = "converged"
            break
    record = records.episode_metrics(
        outcome=outcome, steps=done, dt=dt, converged_final=world.converged(),
        path_length=path, straight_distance=np.hypot(*(start[:, :2] - world.targets[:, :2]).T),
        first_arrival_step=arrival, controller_seconds=np.asarray(ctrl_s),
        min_clearance=min_clear, limit_excess=np.asarray(excess),
        step_seconds=np.asarray(step_s))
    if world.walls or user is not None:
        record["collided_with"] = None if contact is None else contact[0]
    if user is not None:
        record["user_clearance_min_m"] = 0.0 if contact and contact[0] == "user" else float(
            user_clear)
    for proc in procs:
        record.update(proc.record())
    if calls:
        record["solver"] = records.solver_summary(calls)
    if calls or fallbacks:
        record["fallbacks"] = fallbacks
    if contact is not None and any(failed):
        record["contact_after_failed_solve"] = _failed_before(contact, failed, dt)
    return Episode(record=record, world=world, start=start,
                   trajectory=None if traj is None else np.stack(traj),
                   targets=None if targets is None else np.stack(targets),
                   user=None if user_path is None else np.stack(user_path), contact=contact,
                   controller_seconds=np.asarray(ctrl_s), step_seconds=np.asarray(step_s),
                   solver_calls=calls)


def _failed_before(contact: tuple[str, int, int], failed: list[set[int]], dt: float,
                   window_s: float = 1.0) -> bool:
    """Whether a robot of the colliding pair had a failed solver call in the `window_s`
    seconds before the contact (the steps up to and including the colliding one)."""
    kind, a, b = contact
    robots = {a, b} if kind == "robot" else {a}
    steps = max(1, math.ceil(window_s / dt - 1e-9))
    return any(robots & f for f in failed[-steps:])


def _disturbances(procs: list, world: World, t: float
                  ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The processes' external velocities (summed) and held robots (any) for this step."""
    external = hold = None
    for proc in procs:
        e, h = proc.disturbance(world, t)
        if e is not None:
            external = e if external is None else external + e
        if h is not None:
            hold = h if hold is None else hold | h
    return external, hold
