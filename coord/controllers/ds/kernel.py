"""The control-point loop shared by the dynamical-system controllers (VPFM and its baselines).

For every (control point, sensed neighbour) row it evaluates the equations of `coord.controllers.ds.fields`
and reduces them per control point: the modulated attraction averaged by the dynamic weights
(7), the largest repulsion (10)-(12), their sum (13) and the fusion weight (14). What differs
between the methods is a switch here (`Switches`), not a copy of the math.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from coord.controllers.ds.cache_key import inlined_sources, sources_stamp
from coord.controllers.ds.fields import (
    attraction,
    code_safety_gain,
    code_safety_range,
    critical_gamma,
    dynamic_weight,
    eigenvalues,
    emergency_speed,
    gamma_buffer,
    gamma_plain,
    modulate,
    modulated_attraction,
    obstacle_weights,
    repulsion_range,
    repulsion_speed,
    repulsion_strength,
    rigid_velocity,
    safety_gain,
)
from coord.controllers.ds.obstacles import with_obstacles
from coord.sim.proximity import Proximity
from coord.sim.world import World

_MIN_DISTANCE = 1e-9  # d = 0 is a collision (paper Sec. III-D); keeps Gamma - 1 positive

# how a control point combines the attraction modulated by each neighbour
COMBINE_LINEAR, COMBINE_ANGLE, COMBINE_PRODUCT = 0, 1, 2  # product: M = prod_k M_k(w_k), ref. [23]
COMBINE = {"linear": COMBINE_LINEAR, "angle": COMBINE_ANGLE, "product": COMBINE_PRODUCT}
# which neighbour's repulsion a control point takes
FROM_LARGEST, FROM_NEAREST = 0, 1
REPULSION_FROM = {"largest": FROM_LARGEST, "nearest": FROM_NEAREST}
# what part of the neighbour's point velocity enters (2); "none" treats neighbours as static;
# "public_code": the code's one velocity per point shared by all neighbours (`_code_velocity`)
NBR_FULL, NBR_APPROACHING_NORMAL, NBR_NONE, NBR_CODE = 0, 1, 2, 3
NEIGHBOR_VELOCITY = {"full": NBR_FULL, "approaching_normal": NBR_APPROACHING_NORMAL,
                     "none": NBR_NONE, "public_code": NBR_CODE}
_CODE_NORMAL_GAIN = 1.3  # the public code's gain on a neighbour's approaching normal speed
# the distance function Gamma_k(d)
DIST_BUFFER, DIST_PLAIN = 0, 1
DISTANCE = {"buffer": DIST_BUFFER, "plain": DIST_PLAIN}
# the repulsive term added to the attraction (13); "code_safety": the public code's Safe-HDSM
REP_NONE, REP_REGULATED, REP_SAFETY, REP_CODE_SAFETY = 0, 1, 2, 3
REPULSION = {"none": REP_NONE, "regulated": REP_REGULATED, "safety": REP_SAFETY,
             "code_safety": REP_CODE_SAFETY}


class Switches(NamedTuple):
    """Numeric switches of the kernel; the defaults are VPFM as the paper writes it, and each
    method's config states only where it differs."""

    modulation: bool = True   # modulate the attraction (2)-(8)
    repulsion: int = REP_REGULATED  # REPULSION: none, VPFM's (10)-(12), Safe-HDSM's safety
    distance: int = DIST_BUFFER     # DISTANCE: buffered (9) or plain d + 1
    c_n: float = 1.0
    c_e: float = 1.0
    beta: float = 0.01
    no_tail_effect: bool = False   # lambda_n = 1 where the point moves away from the neighbour
    modulation_cutoff: float = np.inf  # modulate only from rows with Gamma < cutoff
    radial_basis: bool = False     # E = [radial direction from x_k,ref, surface tangent]
    neighbor_velocity: int = NBR_FULL   # NEIGHBOR_VELOCITY
    combine: int = COMBINE_LINEAR       # COMBINE
    repulsion_from: int = FROM_LARGEST  # REPULSION_FROM
    gamma_crit_near: float = 1.1  # Safe-HDSM critical Gamma near the goal
    gamma_crit_far: float = 1.3  # ... and far from it
    emergency_gamma: float = 0.0  # > 1: a point with Gamma below it gets DSM's emergency push
    emergency_code: bool = False  # the push's form: the public code's (replaces the row's
    # modulated velocity by a radial push) or ours (v_max along n added after the combination)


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
                   *sw)


@numba.njit(nogil=True)  # not cached itself: compiled into the stamped entry point below
def _kernel(points, attractors, point, robot, nbr, dist, normal, poses, vel, buffer, r_sen,
            d_hat, v_push, n_robots, modulation, repulsion, distance, c_n, c_e, beta,
            no_tail_effect, cutoff, radial_basis, neighbor_velocity, combine, repulsion_from,
            gamma_crit_near, gamma_crit_far, emergency_gamma,
            emergency_code):  # pragma: no cover
    n_pts = points.shape[0]
    f = np.empty((n_pts, 2))
    for p in range(n_pts):
        f[p, 0], f[p, 1] = attraction(points[p, 0], points[p, 1], attractors[p, 0],
                                      attractors[p, 1])  # (1)
    w_sum = np.zeros(n_pts)
    acc = np.zeros((n_pts, 3))  # linear: sum w v; angle: sum w angle, sum w |v|
    weight = np.zeros(n_pts)
    rep = np.zeros((n_pts, 2))
    rep_key = np.full(n_pts, -np.inf)
    repelled = np.zeros(n_pts, np.bool_)  # the point is in some neighbour's repulsion range
    gam = np.empty(len(point))  # Gamma_k(x) of every row (9), or plain d + 1
    w_row = np.empty(len(point))  # its dynamic weight (8)
    for r in range(len(point)):
        d = max(dist[r], _MIN_DISTANCE)
        gam[r] = gamma_buffer(d, buffer[nbr[r]], beta) if distance == DIST_BUFFER else gamma_plain(d)
        w_row[r] = dynamic_weight(gam[r], r_sen[robot[r]])
    shared = np.zeros((n_pts, 2))  # "public_code": the one neighbour velocity of each point
    if modulation and neighbor_velocity == NBR_CODE:
        _code_velocity(points, point, nbr, gam, w_row, normal, poses, vel, cutoff, shared)
    for r in range(len(point)):
        p, i, k = point[r], robot[r], nbr[r]
        x, y = points[p, 0], points[p, 1]
        nx, ny = normal[r, 0], normal[r, 1]
        d = max(dist[r], _MIN_DISTANCE)
        g, w = gam[r], w_row[r]
        weight[p] = max(weight[p], w)  # (14)
        fx, fy = f[p, 0], f[p, 1]
        if modulation and g < cutoff:
            ox, oy = x - poses[k, 0], y - poses[k, 1]
            ux, uy = rigid_velocity(vel[k, 0], vel[k, 1], vel[k, 2], ox, oy)  # (3)
            if neighbor_velocity == NBR_APPROACHING_NORMAL:
                s = max(ux * nx + uy * ny, 0.0)
                ux, uy = s * nx, s * ny
            elif neighbor_velocity == NBR_NONE and k < n_robots:
                ux, uy = 0.0, 0.0  # obstacles keep their velocity (walls: 0; the user: its)
            elif neighbor_velocity == NBR_CODE:
                ux, uy = shared[p, 0], shared[p, 1]
            lam_n, lam_e = eigenvalues(g, c_n, c_e)  # (6)
            ex, ey = -ny, nx  # (5)
            cx, cy = nx, ny  # the compressed direction of E
            if radial_basis:
                norm = max(np.hypot(ox, oy), 1e-12)
                # M amplifies by about 1 / (Gamma |r . n|); at a singular E keep [n e]
                if abs(ox * nx + oy * ny) > 1e-6 * norm:
                    cx, cy = ox / norm, oy / norm
            if no_tail_effect and ((fx - ux) * ey - (fy - uy) * ex) / (cx * ey - cy * ex) > 0.0:
                lam_n = 1.0  # the relative velocity's coordinate along E's first column > 0
            vx, vy = modulated_attraction(fx, fy, ux, uy, cx, cy, ex, ey, lam_n, lam_e)  # (2)
            if emergency_code and g < emergency_gamma:  # the row's velocity: a radial push
                s = emergency_speed(g, emergency_gamma) / max(np.hypot(ox, oy), 1e-12)
                vx, vy = ux + s * ox, uy + s * oy
            w_sum[p] += w
            if combine == COMBINE_PRODUCT:
                pass  # combined after this loop, per point
            elif combine == COMBINE_LINEAR:  # (7)
                acc[p, 0] += w * vx
                acc[p, 1] += w * vy
            else:  # angles of the modulated relative velocities from f - u (u: "public_code" only)
                bx, by = fx - shared[p, 0], fy - shared[p, 1]
                rx, ry = vx - shared[p, 0], vy - shared[p, 1]
                acc[p, 0] += w * np.arctan2(bx * ry - by * rx, bx * rx + by * ry)
                acc[p, 1] += w * np.hypot(rx, ry)
        if repulsion == REP_REGULATED:
            reach = repulsion_range(d_hat[k], buffer[k], r_sen[k], beta)  # (11)
            delta = repulsion_strength(d_hat[k], buffer[k], r_sen[k])  # (12)
            s = repulsion_speed(g, delta, r_sen[k], reach)  # (10)
            repelled[p] = repelled[p] or s > 0.0
            key = s if repulsion_from == FROM_LARGEST else -d
            if key > rep_key[p]:
                rep_key[p] = key
                rep[p, 0], rep[p, 1] = s * nx, s * ny
    xdot = np.empty((n_pts, 2))
    if combine == COMBINE_PRODUCT:
        _product_modulation(f, points, point, nbr, gam, normal, poses, vel, c_n, c_e,
                            neighbor_velocity, cutoff, modulation, acc, n_robots)
    for p in range(n_pts):
        vx, vy = f[p, 0], f[p, 1]
        if w_sum[p] > 0.0:
            if combine == COMBINE_PRODUCT:
                vx, vy = acc[p, 0], acc[p, 1]
            elif combine == COMBINE_LINEAR:
                vx, vy = acc[p, 0] / w_sum[p], acc[p, 1] / w_sum[p]
            else:
                a, mag = acc[p, 0] / w_sum[p], acc[p, 1] / w_sum[p]
                bx, by = f[p, 0] - shared[p, 0], f[p, 1] - shared[p, 1]
                bn = max(np.hypot(bx, by), 1e-12)
                c, s = np.cos(a), np.sin(a)
                vx = mag * (c * bx - s * by) / bn + shared[p, 0]
                vy = mag * (s * bx + c * by) / bn + shared[p, 1]
        xdot[p, 0], xdot[p, 1] = vx, vy
        if weight[p] == 0.0:
            weight[p] = 1.0
    if repulsion == REP_SAFETY:  # Safe-HDSM: a reflex against approaching, from the receiver's view
        for r in range(len(point)):
            p, i = point[r], robot[r]
            nx, ny = normal[r, 0], normal[r, 1]
            approach = -(xdot[p, 0] * nx + xdot[p, 1] * ny)
            if approach <= 0.0:
                continue
            g = gam[r]
            g_crit = critical_gamma(d_hat[i], buffer[i], r_sen[i], gamma_crit_near, gamma_crit_far)
            s = safety_gain(g, g_crit)
            repelled[p] = repelled[p] or s > 0.0
            if s > rep_key[p]:
                rep_key[p] = s
                rep[p, 0], rep[p, 1] = s * nx, s * ny
    if repulsion == REP_CODE_SAFETY:  # the public code's Safe-HDSM: from the nearest neighbour, approaching or not
        for r in range(len(point)):
            p, i = point[r], robot[r]
            d = max(dist[r], _MIN_DISTANCE)
            if -d <= rep_key[p]:
                continue
            rep_key[p] = -d
            s = code_safety_gain(gam[r], code_safety_range(d_hat[i], r_sen[i]))
            repelled[p] = s > 0.0
            rep[p, 0], rep[p, 1] = s * normal[r, 0], s * normal[r, 1]
    if emergency_gamma > 1.0 and not emergency_code:  # the v_max form of DSM's push, nearest row
        near = np.full(n_pts, -1, np.int64)
        for r in range(len(point)):
            p = point[r]
            if gam[r] < emergency_gamma and (near[p] < 0 or dist[r] < dist[near[p]]):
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
    for p in range(n_pts):
        xdot[p, 0] += rep[p, 0]  # (13)
        xdot[p, 1] += rep[p, 1]
    return xdot, weight, repelled


@numba.njit(nogil=True)  # compiled only into the stamped entry point
def _code_velocity(points, point, nbr, gam, w_row, normal, poses, vel, cutoff,
                   out):  # pragma: no cover
    """The public code's neighbour velocity in (2): one per control point, the mean over the
    modulating neighbours (Gamma < cutoff) with the weights (8) of e^-(Gamma-1) (1.3 x the
    approaching normal part of R_k's linear velocity + omega_k x (x - x_k,ref)). Into out."""
    w_sum = np.zeros(len(points))
    for r in range(len(point)):
        p, k, g = point[r], nbr[r], gam[r]
        if not g < cutoff:
            continue
        nx, ny = normal[r, 0], normal[r, 1]
        s = _CODE_NORMAL_GAIN * max(vel[k, 0] * nx + vel[k, 1] * ny, 0.0)
        ox, oy = points[p, 0] - poses[k, 0], points[p, 1] - poses[k, 1]
        fade = np.exp(1.0 - max(g, 1.0))
        w = w_row[r]  # (8)
        out[p, 0] += w * fade * (s * nx - vel[k, 2] * oy)
        out[p, 1] += w * fade * (s * ny + vel[k, 2] * ox)
        w_sum[p] += w
    for p in range(len(points)):
        if w_sum[p] > 0.0:
            out[p, 0] /= w_sum[p]
            out[p, 1] /= w_sum[p]


@numba.njit(nogil=True)  # compiled only into the stamped entry point
def _product_modulation(f, points, point, nbr, gam, normal, poses, vel, c_n, c_e,
                        neighbor_velocity, cutoff, modulation, out,
                        n_robots):  # pragma: no cover
    """Ref. [23]'s combination: v = prod_k M_k (f - u) + u, each M_k with eigenvalues
    1 -+ w_k c / Gamma_k (6) and the weights of `obstacle_weights`; u is the weighted mean of
    the neighbours' point velocities (zero for static neighbours). Writes v into out[:, :2]."""
    n_pts = f.shape[0]
    count = np.zeros(n_pts + 1, np.int64)
    for r in range(len(point)):
        count[point[r] + 1] += 1
    start = np.cumsum(count)
    order = np.empty(len(point), np.int64)
    fill = start[:-1].copy()
    for r in range(len(point)):
        order[fill[point[r]]] = r
        fill[point[r]] += 1
    for p in range(n_pts):
        rows = order[start[p]:start[p + 1]]
        g = gam[rows]
        keep = g < cutoff
        if not modulation or not keep.any():
            out[p, 0], out[p, 1] = f[p, 0], f[p, 1]
            continue
        rows, g = rows[keep], g[keep]
        w = obstacle_weights(g)
        ux, uy = 0.0, 0.0
        for j in range(len(rows)):
            k = nbr[rows[j]]
            if neighbor_velocity != NBR_NONE or k >= n_robots:  # obstacles: their velocity
                vx, vy = rigid_velocity(vel[k, 0], vel[k, 1], vel[k, 2],
                                        points[p, 0] - poses[k, 0], points[p, 1] - poses[k, 1])
                ux, uy = ux + w[j] * vx / w.sum(), uy + w[j] * vy / w.sum()
        vx, vy = f[p, 0] - ux, f[p, 1] - uy
        for j in range(len(rows) - 1, -1, -1):
            nx, ny = normal[rows[j], 0], normal[rows[j], 1]
            lam_n, lam_e = eigenvalues(g[j], c_n * w[j], c_e * w[j])  # (6)
            vx, vy = modulate(vx, vy, nx, ny, -ny, nx, lam_n, lam_e)  # (4)(5)
        out[p, 0], out[p, 1] = vx + ux, vy + uy  # (2)


def _stamped_entry(stamp: str):
    """The kernel's cached entry point. numba keys a cache entry on the function's own file
    and on the contents of its closure, not on the files of the functions it inlines; the
    closure holds `stamp`, so an edit of any inlined source gives a new key (a recompile)."""

    @numba.njit(cache=True, nogil=True)
    def kernel(points, attractors, point, robot, nbr, dist, normal, poses, vel, buffer,
               r_sen, d_hat, v_push, n_robots, modulation, repulsion, distance, c_n, c_e, beta,
               no_tail_effect, cutoff, radial_basis, neighbor_velocity, combine, repulsion_from,
               gamma_crit_near, gamma_crit_far, emergency_gamma,
               emergency_code):  # pragma: no cover
        stamp  # noqa: B018 - a closure variable, so part of numba's cache key
        return _kernel(points, attractors, point, robot, nbr, dist, normal, poses, vel,
                       buffer, r_sen, d_hat, v_push, n_robots, modulation, repulsion, distance,
                       c_n, c_e, beta, no_tail_effect, cutoff, radial_basis, neighbor_velocity,
                       combine, repulsion_from, gamma_crit_near,
                       gamma_crit_far, emergency_gamma, emergency_code)

    return kernel


_KERNEL = _stamped_entry(sources_stamp(inlined_sources(__name__)))
