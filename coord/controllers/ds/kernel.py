"""The control-point loop shared by the dynamical-system controllers (VPFM and its baselines).

For every (control point, sensed neighbour) row it evaluates the equations of
`coord.controllers.ds.fields` and reduces them per control point, in three stages: the
attraction (1); its modulation by each neighbour, averaged by the dynamic weights (7); the
largest repulsion (10)-(12), added to it (13); with the fusion weight (14). What differs
between the methods is a switch (`Switches`, passed to the compiled kernel as one tuple), not
a copy of the math.
"""

from __future__ import annotations

import numba
import numpy as np

from coord.controllers.ds import switches
from coord.controllers.ds.combinations import code_velocity, product_modulation
from coord.controllers.ds.fields import (
    attraction,
    code_safety_gain,
    code_safety_range,
    critical_gamma,
    dynamic_weight,
    eigenvalues,
    emergency_speed,
    gamma_buffer,
    gamma_code,
    gamma_plain,
    modulated_attraction,
    repulsion_range,
    repulsion_speed,
    repulsion_strength,
    rigid_velocity,
    safety_gain,
)
from coord.controllers.ds.obstacles import with_obstacles
from coord.controllers.ds.switches import (
    COMBINE_LINEAR,
    COMBINE_PRODUCT,
    DIST_BUFFER,
    DIST_CODE,
    FROM_LARGEST,
    NBR_APPROACHING_NORMAL,
    NBR_CODE,
    NBR_NONE,
    REP_CODE_SAFETY,
    REP_REGULATED,
    REP_SAFETY,
    Switches,
)
from coord.sim.cache_key import inlined_sources, sources_stamp
from coord.sim.proximity import Proximity
from coord.sim.world import World

_MIN_DISTANCE = 1e-9  # d = 0 is a collision (paper Sec. III-D); keeps Gamma - 1 positive

def point_velocities(world: World, prox: Proximity, attractors: np.ndarray,
                     sw: Switches) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Desired velocity (13), fusion weight (14) and whether a repulsion acts on it, of every
    control point; points of robots that sense nobody keep their attraction (1) and weight 1
    (W = I)."""
    d_hat = np.hypot(world.poses[:, 0] - world.targets[:, 0],
                     world.poses[:, 1] - world.targets[:, 1])  # shared by local communication
    v_push = world.v_max[world.control_owner]  # the emergency push's speed
    poses, vel, buffer, r_sen = world.poses, world.velocities, world.buffer, world.sensing_radius
    if world.n_obstacles:
        poses, vel, buffer, r_sen, d_hat = with_obstacles(world, d_hat)
    return _KERNEL(prox.points, attractors, prox.point, prox.robot, prox.neighbor,
                   prox.distance, prox.normal, poses, vel, buffer, r_sen, d_hat, v_push, world.n,
                   sw)


@numba.njit(nogil=True)  # not cached itself: compiled into the stamped entry point below
def _kernel(points, attractors, point, robot, nbr, dist, normal, poses, vel, buffer, r_sen,
            d_hat, v_push, n_robots, sw):  # pragma: no cover
    f = _attraction(points, attractors)  # (1)
    gam, w_row, weight = _row_weights(point, robot, nbr, dist, buffer, r_sen, len(points), sw)
    xdot = _modulation(f, points, point, nbr, gam, w_row, normal, poses, vel, n_robots, sw)
    rep, repelled = _repulsion(xdot, point, robot, nbr, dist, gam, normal, buffer, r_sen,
                               d_hat, v_push, sw)
    for p in range(len(points)):
        xdot[p, 0] += rep[p, 0]  # (13)
        xdot[p, 1] += rep[p, 1]
    return xdot, weight, repelled


@numba.njit(nogil=True)  # compiled only into the stamped entry point
def _attraction(points, attractors):  # pragma: no cover
    """The attraction (1) of every control point."""
    f = np.empty((points.shape[0], 2))
    for p in range(points.shape[0]):
        f[p, 0], f[p, 1] = attraction(points[p, 0], points[p, 1], attractors[p, 0],
                                      attractors[p, 1])  # (1)
    return f


@numba.njit(nogil=True)  # compiled only into the stamped entry point
def _row_weights(point, robot, nbr, dist, buffer, r_sen, n_pts, sw):  # pragma: no cover
    """Gamma_k(x) of every (point, neighbour) row (9) (or plain d + 1), its dynamic weight
    (8) and every point's fusion weight (14): the largest of its rows', 1 (W = I) without
    rows."""
    gam = np.empty(len(point))
    w_row = np.empty(len(point))
    weight = np.zeros(n_pts)
    for r in range(len(point)):
        d = max(dist[r], _MIN_DISTANCE)
        if sw.distance == DIST_BUFFER:
            gam[r] = gamma_buffer(d, buffer[nbr[r]], sw.beta)
        elif sw.distance == DIST_CODE:
            gam[r] = gamma_code(d, buffer[nbr[r]])
        else:
            gam[r] = gamma_plain(d)
        w_row[r] = dynamic_weight(gam[r], r_sen[robot[r]])
        weight[point[r]] = max(weight[point[r]], w_row[r])  # (14)
    for p in range(n_pts):
        if weight[p] == 0.0:
            weight[p] = 1.0
    return gam, w_row, weight


@numba.njit(nogil=True)  # compiled only into the stamped entry point
def _modulation(f, points, point, nbr, gam, w_row, normal, poses, vel, n_robots,
                sw):  # pragma: no cover
    """The attraction of every control point modulated by each neighbour (2)-(6) and
    combined over its neighbours (7) (or by `sw.combine`'s rule); points without modulating
    rows keep f."""
    n_pts = f.shape[0]
    w_sum = np.zeros(n_pts)
    acc = np.zeros((n_pts, 3))  # linear: sum w v; angle: sum w angle, sum w |v|
    shared = np.zeros((n_pts, 2))  # "public_code": the one neighbour velocity of each point
    if sw.modulation and sw.neighbor_velocity == NBR_CODE:
        code_velocity(points, point, nbr, gam, w_row, normal, poses, vel,
                       sw.modulation_cutoff, shared)
    for r in range(len(point)):
        g = gam[r]
        if not (sw.modulation and g < sw.modulation_cutoff):
            continue
        p, k = point[r], nbr[r]
        x, y = points[p, 0], points[p, 1]
        nx, ny = normal[r, 0], normal[r, 1]
        w = w_row[r]
        fx, fy = f[p, 0], f[p, 1]
        ox, oy = x - poses[k, 0], y - poses[k, 1]
        ux, uy = rigid_velocity(vel[k, 0], vel[k, 1], vel[k, 2], ox, oy)  # (3)
        if sw.neighbor_velocity == NBR_APPROACHING_NORMAL:
            s = max(ux * nx + uy * ny, 0.0)
            ux, uy = s * nx, s * ny
        elif sw.neighbor_velocity == NBR_NONE and k < n_robots:
            ux, uy = 0.0, 0.0  # obstacles keep their velocity (walls: 0; the user: its)
        elif sw.neighbor_velocity == NBR_CODE:
            ux, uy = shared[p, 0], shared[p, 1]
        lam_n, lam_e = eigenvalues(g, sw.c_n, sw.c_e)  # (6)
        ex, ey = -ny, nx  # (5)
        cx, cy = nx, ny  # the compressed direction of E
        if sw.radial_basis:
            norm = max(np.hypot(ox, oy), 1e-12)
            # M amplifies by about 1 / (Gamma |r . n|); at a singular E keep [n e]
            if abs(ox * nx + oy * ny) > 1e-6 * norm:
                cx, cy = ox / norm, oy / norm
        if sw.no_tail_effect and ((fx - ux) * ey - (fy - uy) * ex) / (cx * ey - cy * ex) > 0.0:
            lam_n = 1.0  # the relative velocity's coordinate along E's first column > 0
        vx, vy = modulated_attraction(fx, fy, ux, uy, cx, cy, ex, ey, lam_n, lam_e)  # (2)
        if sw.emergency_code and g < sw.emergency_gamma:  # the row's velocity: a radial push
            s = emergency_speed(g, sw.emergency_gamma) / max(np.hypot(ox, oy), 1e-12)
            vx, vy = ux + s * ox, uy + s * oy
        w_sum[p] += w
        if sw.combine == COMBINE_PRODUCT:
            pass  # combined after this loop, per point
        elif sw.combine == COMBINE_LINEAR:  # (7)
            acc[p, 0] += w * vx
            acc[p, 1] += w * vy
        else:  # angles of the modulated relative velocities from f - u (u: "public_code" only)
            bx, by = fx - shared[p, 0], fy - shared[p, 1]
            rx, ry = vx - shared[p, 0], vy - shared[p, 1]
            acc[p, 0] += w * np.arctan2(bx * ry - by * rx, bx * rx + by * ry)
            acc[p, 1] += w * np.hypot(rx, ry)
    if sw.combine == COMBINE_PRODUCT:
        product_modulation(f, points, point, nbr, gam, normal, poses, vel, sw.c_n, sw.c_e,
                           sw.neighbor_velocity == NBR_NONE, sw.modulation_cutoff,
                           sw.modulation, acc, n_robots)
    xdot = np.empty((n_pts, 2))
    for p in range(n_pts):
        vx, vy = f[p, 0], f[p, 1]
        if w_sum[p] > 0.0:
            if sw.combine == COMBINE_PRODUCT:
                vx, vy = acc[p, 0], acc[p, 1]
            elif sw.combine == COMBINE_LINEAR:
                vx, vy = acc[p, 0] / w_sum[p], acc[p, 1] / w_sum[p]
            else:
                a, mag = acc[p, 0] / w_sum[p], acc[p, 1] / w_sum[p]
                bx, by = f[p, 0] - shared[p, 0], f[p, 1] - shared[p, 1]
                bn = max(np.hypot(bx, by), 1e-12)
                c, s = np.cos(a), np.sin(a)
                vx = mag * (c * bx - s * by) / bn + shared[p, 0]
                vy = mag * (s * bx + c * by) / bn + shared[p, 1]
        xdot[p, 0], xdot[p, 1] = vx, vy
    return xdot


@numba.njit(nogil=True)  # compiled only into the stamped entry point
def _repulsion(xdot, point, robot, nbr, dist, gam, normal, buffer, r_sen, d_hat, v_push,
               sw):  # pragma: no cover
    """The repulsive term of every control point for (13), by `sw.repulsion`: VPFM's
    regulated repulsion (10)-(12), Safe-HDSM's safety reflex or the public code's; and
    whether one acts on the point. DSM's v_max emergency push adds to xdot in place."""
    n_pts = xdot.shape[0]
    rep = np.zeros((n_pts, 2))
    rep_key = np.full(n_pts, -np.inf)
    repelled = np.zeros(n_pts, np.bool_)  # the point is in some neighbour's repulsion range
    if sw.repulsion == REP_REGULATED:
        for r in range(len(point)):
            p, k = point[r], nbr[r]
            d = max(dist[r], _MIN_DISTANCE)
            reach = repulsion_range(d_hat[k], buffer[k], r_sen[k], sw.beta)  # (11)
            delta = repulsion_strength(d_hat[k], buffer[k], r_sen[k])  # (12)
            s = repulsion_speed(gam[r], delta, r_sen[k], reach)  # (10)
            repelled[p] = repelled[p] or s > 0.0
            key = s if sw.repulsion_from == FROM_LARGEST else -d
            if key > rep_key[p]:
                rep_key[p] = key
                rep[p, 0], rep[p, 1] = s * normal[r, 0], s * normal[r, 1]
    elif sw.repulsion == REP_SAFETY:  # Safe-HDSM: a reflex against approaching, from the receiver's view
        for r in range(len(point)):
            p, i = point[r], robot[r]
            nx, ny = normal[r, 0], normal[r, 1]
            approach = -(xdot[p, 0] * nx + xdot[p, 1] * ny)
            if approach <= 0.0:
                continue
            g_crit = critical_gamma(d_hat[i], buffer[i], r_sen[i], sw.gamma_crit_near,
                                    sw.gamma_crit_far)
            s = safety_gain(gam[r], g_crit)
            repelled[p] = repelled[p] or s > 0.0
            if s > rep_key[p]:
                rep_key[p] = s
                rep[p, 0], rep[p, 1] = s * nx, s * ny
    elif sw.repulsion == REP_CODE_SAFETY:  # the public code's Safe-HDSM: from the nearest neighbour, approaching or not
        for r in range(len(point)):
            p, i = point[r], robot[r]
            d = max(dist[r], _MIN_DISTANCE)
            if -d <= rep_key[p]:
                continue
            rep_key[p] = -d
            s = code_safety_gain(gam[r], code_safety_range(d_hat[i], r_sen[i]))
            repelled[p] = s > 0.0
            rep[p, 0], rep[p, 1] = s * normal[r, 0], s * normal[r, 1]
    if sw.emergency_gamma > 1.0 and not sw.emergency_code:  # the v_max form of DSM's push, nearest row
        near = np.full(n_pts, -1, np.int64)
        for r in range(len(point)):
            p = point[r]
            if gam[r] < sw.emergency_gamma and (near[p] < 0 or dist[r] < dist[near[p]]):
                near[p] = r
        for p in range(n_pts):
            r = near[p]
            if r < 0:
                continue
            nx, ny = normal[r, 0], normal[r, 1]
            s = max(-(xdot[p, 0] * nx + xdot[p, 1] * ny), 0.0) + v_push[p]
            xdot[p, 0] += s * nx  # the approach along n removed, v_max away from R_k
            xdot[p, 1] += s * ny
            repelled[p] = True
    return rep, repelled


def _stamped_entry(stamp: str):
    """The kernel's cached entry point. numba keys a cache entry on the function's own file
    and on the contents of its closure, not on the files of the functions it inlines; the
    closure holds `stamp`, so an edit of any inlined source gives a new key (a recompile)."""

    @numba.njit(cache=True, nogil=True)
    def kernel(points, attractors, point, robot, nbr, dist, normal, poses, vel, buffer,
               r_sen, d_hat, v_push, n_robots, sw):  # pragma: no cover
        stamp  # noqa: B018 - a closure variable, so part of numba's cache key
        return _kernel(points, attractors, point, robot, nbr, dist, normal, poses, vel,
                       buffer, r_sen, d_hat, v_push, n_robots, sw)

    return kernel


# the switches' values are compiled in as constants, so their file is part of the stamp too
STAMPED_SOURCES = inlined_sources(__name__) + [switches.__file__]
_KERNEL = _stamped_entry(sources_stamp(STAMPED_SOURCES))
