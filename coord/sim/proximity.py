"""What each robot senses: rows of (own control point, sensed neighbour) with distance and normal.

Robot k is sensed by robot i when some control point of i lies within i's sensing radius of
k's boundary (paper Sec. III-A: "R_k enters the sensing range r_sen of R_i"); every control
point of i then gets one row for k. Candidate pairs are culled first by a KD-tree on
reference points (reach: the largest sensing radius plus twice the largest circumradius).
Rows are grouped by pair (i, k) in order of i, then k.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from coord.sim.geometry import candidate_pairs, outward_normal, point_to_polygon
from coord.sim.world import World


@dataclass(frozen=True)
class Proximity:
    points: np.ndarray     # (P, 2) world control points
    point: np.ndarray      # (R,) control point of each row
    robot: np.ndarray      # (R,) robot i owning that point
    neighbor: np.ndarray   # (R,) sensed robot k
    distance: np.ndarray   # (R,) d_k(x), shortest distance to R_k's boundary
    closest: np.ndarray    # (R, 2) x_k,min
    normal: np.ndarray     # (R, 2) n_k(x), unit, from x_k,min toward x (outward)


def sense(world: World) -> Proximity:
    """All (control point, sensed neighbour) rows at the world's current poses."""
    pts = world.control_world()
    reach = float(world.sensing_radius.max() + 2 * world.shapes.circumradius.max())
    pi, pk = candidate_pairs(world.poses[:, :2], reach)
    ea, eb = world.shapes.world_edges(world.poses)
    point, robot, nbr, dist, closest, normal = _rows(
        pts, world.control_start, pi, pk, ea, eb, world.sensing_radius)
    return Proximity(pts, point, robot, nbr, dist, closest, normal)


@numba.njit(cache=True, nogil=True)
def _rows(pts, cstart, pi, pk, ea, eb, r_sen):  # pragma: no cover
    n_rows = 0
    for q in range(len(pi)):
        n_rows += cstart[pi[q] + 1] - cstart[pi[q]]
    point = np.empty(n_rows, np.int64)
    robot = np.empty(n_rows, np.int64)
    nbr = np.empty(n_rows, np.int64)
    dist = np.empty(n_rows)
    closest = np.empty((n_rows, 2))
    normal = np.empty((n_rows, 2))
    r = 0
    for q in range(len(pi)):
        i, k = pi[q], pk[q]
        r0, dmin = r, np.inf
        for p in range(cstart[i], cstart[i + 1]):
            px, py = pts[p, 0], pts[p, 1]
            d, cx, cy, inside = point_to_polygon(px, py, ea[k], eb[k])
            point[r], robot[r], nbr[r], dist[r] = p, i, k, d
            closest[r, 0], closest[r, 1] = cx, cy
            normal[r, 0], normal[r, 1] = outward_normal(px, py, cx, cy, d, inside)
            dmin = min(dmin, d)
            r += 1
        if dmin > r_sen[i]:
            r = r0  # not sensed: drop the pair's rows
    return point[:r], robot[:r], nbr[:r], dist[:r], closest[:r], normal[:r]


def point_pairs(prox: Proximity) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          np.ndarray]:
    """Every row read from both sides: (i, k, d, p_i on R_i, p_k on R_k) for i's control points
    against k, then for k's control points against i (roles swapped). The vertices being
    control points, the smallest d of a pair is the exact polygon distance when they do not
    overlap, and its points are the nearest points."""
    own = prox.points[prox.point]
    return (np.r_[prox.robot, prox.neighbor], np.r_[prox.neighbor, prox.robot],
            np.r_[prox.distance, prox.distance], np.vstack([own, prox.closest]),
            np.vstack([prox.closest, own]))


def obstacle_point_velocity(world: World, j: int, points: np.ndarray) -> np.ndarray:
    """World-frame velocity (R, 2) of obstacle j (wall j for j < len(walls), the user for
    j == len(walls)) at the given boundary points: zero for walls, the user's velocity."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if j == len(world.walls) and world.user is not None:
        return np.broadcast_to(np.asarray(world.user.velocity, float), points.shape).copy()
    if not 0 <= j < world.n_obstacles:
        raise IndexError(f"no obstacle {j} (the world has {world.n_obstacles})")
    return np.zeros_like(points)
