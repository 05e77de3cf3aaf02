"""How the DS methods (VPFM and its baselines) see walls and the user: as neighbours k = n + j
(`coord.sim.proximity` obstacle rows), with the per-neighbour quantities of (2)-(12) chosen
here (the paper is silent on them; see `with_obstacles`)."""

from __future__ import annotations

import numpy as np

from coord.sim.geometry import transform
from coord.sim.world import World


def with_obstacles(world: World, d_hat: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per-neighbour arrays (poses, velocities, buffer, r_sen, d_hat) extended by the
    obstacles (rows n + j, `coord.sim.proximity`), as the DS methods see them:

    - a wall is static and at its target: velocity 0, d_hat = 0, so (11) shrinks its repulsion
      range to its buffer and (12) its strength to b / r_sen (the paper's public code also
      counts walls as converged and lets them repel only close to their surface);
    - the user (non-reactive, paper Sec. III-A) shares its distance to its own goal as d_hat
      (`World.user_goal`; inf, never converged, when it has none): (11)(12) regulate its
      repulsion like a robot's, full while it walks, down to its buffer once it stands at its
      goal (else a user standing within r_sen of a piece would hold it off its target for
      ever); its velocity enters (2)(3) as a neighbour's (omega = 0 about its centre), also for
      a method that takes robot neighbours as static (DSM's default), as [23] treats moving
      obstacles;
    - buffer: `World.wall_buffer` / `World.user_buffer` (None: the robots' largest);
      r_sen: the robots' largest sensing radius (an obstacle has no sensor; (10)-(12) need one).
    A wall's reference point (for `radial_basis`) is the centroid of its vertices.
    """
    n_o = world.n_obstacles
    b_default = float(world.buffer.max())
    o_pose, o_vel = np.zeros((n_o, 3)), np.zeros((n_o, 3))
    o_buf, o_dhat = np.empty(n_o), np.empty(n_o)
    for j, (poly, pose) in enumerate(world.walls):
        o_pose[j, :2] = transform(poly.vertices, np.asarray(pose, float)).mean(0)
        o_buf[j] = b_default if world.wall_buffer is None else world.wall_buffer
        o_dhat[j] = 0.0
    if world.user is not None:
        j = len(world.walls)
        o_pose[j, :2], o_vel[j, :2] = world.user.position, world.user.velocity
        o_buf[j] = b_default if world.user_buffer is None else world.user_buffer
        goal = world.user_goal
        o_dhat[j] = np.inf if goal is None else float(np.hypot(*(world.user.position - goal)))
    o_rsen = np.full(n_o, float(world.sensing_radius.max()))
    return (np.vstack([world.poses, o_pose]), np.vstack([world.velocities, o_vel]),
            np.r_[world.buffer, o_buf], np.r_[world.sensing_radius, o_rsen], np.r_[d_hat, o_dhat])
