"""What each robot senses: rows of (own control point, sensed neighbour) with distance and normal.

Robot k is sensed by robot i when some control point of i lies within i's sensing radius of
k's boundary (paper Sec. III-A: "R_k enters the sensing range r_sen of R_i"); every control
point of i then gets one row for k. Candidate pairs are culled first by the distance of the
reference points (reach: the largest sensing radius plus twice the largest circumradius; the
control points lie on the polygons, so a pair farther apart senses nothing).
Rows are grouped by pair (i, k) in order of i, then k.

Obstacles (walls, then the user; `World.n_obstacles`) follow the robot rows, grouped by robot,
then obstacle, then control point: one row for every control point of robot i within i's
sensing radius of obstacle j's boundary, with `neighbor = world.n + j`. For a wall the distance
and normal are as for a robot; for the user (a disc) d = |x - c| - radius, the closest point on
the circle and the normal (x - c) / |x - c|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from coord.sim.cache_key import inlined_sources, sources_stamp
from coord.sim.geometry import pose_points, transform, transform_points
from coord.sim.pairs import sweep_pairs
from coord.sim.point_queries import closest_points, outward_normal, point_to_polygon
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
    n_robots: int          # world.n: rows with neighbor >= n_robots are obstacles


class RowBuffers:
    """Arrays the robot rows of `sense` are written into, kept from one step to the next and
    grown when a step has more rows: a step then allocates no row-sized memory (returned to
    the C heap and mapped again every step, such arrays cost more than the rows themselves
    at 200 robots). A `Proximity` sensed into them is valid until the next `sense` into them."""

    def __init__(self) -> None:  # point, robot, neighbor, distance, closest, normal
        index = np.empty(0, np.int64)
        self.arrays = (index, index, index, np.empty(0), np.empty((0, 2)), np.empty((0, 2)))


def sense(world: World, buffers: RowBuffers | None = None) -> Proximity:
    """All (control point, sensed neighbour) rows at the world's current poses: robots first,
    then obstacles (walls, then the user); the robot rows in `buffers` when given."""
    poses = np.ascontiguousarray(world.poses, dtype=np.float64)
    out = RowBuffers() if buffers is None else buffers
    pts, n_rows, out.arrays = _ROBOT_ROWS(
        world.control_body, world.control_owner, world.control_start, np.cos(poses[:, 2]),
        np.sin(poses[:, 2]), poses, world.shapes.body_a, world.shapes.body_b,
        world.shapes.circumradius, world.sensing_radius, out.arrays)
    rows = tuple(a[:n_rows] for a in out.arrays)
    if world.n_obstacles:
        more = obstacle_rows(world, pts)
        rows = tuple(np.concatenate([a, b]) for a, b in zip(rows, more))
    return Proximity(pts, *rows, n_robots=world.n)


def wall_edges(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Edge endpoints (W, E, 2) of the posed walls (padded with zero-length edges)."""
    m = max(len(p.vertices) for p, _ in world.walls)
    ea, eb = np.zeros((len(world.walls), m, 2)), np.zeros((len(world.walls), m, 2))
    for w, (poly, pose) in enumerate(world.walls):
        v = transform(poly.vertices, np.asarray(pose, float))
        ea[w, :len(v)], eb[w, :len(v)] = v, np.roll(v, -1, axis=0)
        ea[w, len(v):] = eb[w, len(v):] = v[0]
    return ea, eb


def obstacle_rows(world: World, pts: np.ndarray) -> tuple[np.ndarray, ...]:
    """The obstacle rows (point, robot, neighbor, distance, closest, normal) of `sense`."""
    owner, r_sen = world.control_owner, world.sensing_radius
    parts = []
    if world.walls:
        ea, eb = wall_edges(world)
        parts.append(_WALL_ROWS(pts, owner, ea, eb, r_sen))
    if world.user is not None:
        c = np.asarray(world.user.position, float)
        rel = pts - c
        norm = np.hypot(rel[:, 0], rel[:, 1])
        normal = rel / np.maximum(norm, 1e-12)[:, None]
        normal[norm <= 1e-12] = (1.0, 0.0)
        d = norm - world.user.radius
        keep = np.flatnonzero(d <= r_sen[owner])
        parts.append((keep, owner[keep], np.full(len(keep), len(world.walls)), d[keep],
                      c + world.user.radius * normal[keep], normal[keep]))
    point, robot, obst, dist, closest, normal = (np.concatenate(x) for x in zip(*parts))
    order = np.lexsort((point, obst, robot))  # by robot, then obstacle, then point
    return (point[order].astype(np.int64), robot[order].astype(np.int64),
            (obst[order] + world.n).astype(np.int64), dist[order], closest[order],
            normal[order])


@numba.njit(nogil=True)  # compiled only into the stamped entry point below
def _wall_rows(pts, owner, ea, eb, r_sen):  # pragma: no cover
    n_w, n_p = ea.shape[0], pts.shape[0]
    point = np.empty(n_w * n_p, np.int64)
    wall = np.empty(n_w * n_p, np.int64)
    dist = np.empty(n_w * n_p)
    closest = np.empty((n_w * n_p, 2))
    normal = np.empty((n_w * n_p, 2))
    r = 0
    for p in range(n_p):
        px, py = pts[p, 0], pts[p, 1]
        for w in range(n_w):
            d, cx, cy, inside = point_to_polygon(px, py, ea, eb, w)
            if d > r_sen[owner[p]] and not inside:
                continue
            point[r], wall[r], dist[r] = p, w, d
            closest[r, 0], closest[r, 1] = cx, cy
            normal[r, 0], normal[r, 1] = outward_normal(px, py, cx, cy, d, inside)
            r += 1
    return point[:r], owner[point[:r]], wall[:r], dist[:r], closest[:r], normal[:r]


def obstacle_point_velocity(world: World, j: int, points: np.ndarray) -> np.ndarray:
    """World-frame velocity (R, 2) of obstacle j at the given boundary points: zero for a
    wall, the user's velocity for the user."""
    points = np.asarray(points, float).reshape(-1, 2)
    if j == len(world.walls) and world.user is not None:
        return np.broadcast_to(np.asarray(world.user.velocity, float), points.shape).copy()
    if not 0 <= j < world.n_obstacles:
        raise IndexError(f"no obstacle {j} (the world has {world.n_obstacles})")
    return np.zeros_like(points)


@numba.njit(nogil=True)  # compiled only into the stamped entry point below
def _rows(pts, cstart, pi, pk, ea, eb, r_sen, out):  # pragma: no cover
    """The rows written into the arrays `out` (new ones, half again as large, when they are
    too small); returns the number of rows and the arrays."""
    n_rows = 0
    for q in range(len(pi)):
        n_rows += cstart[pi[q] + 1] - cstart[pi[q]]
    point, robot, nbr, dist, closest, normal = out
    if len(point) < n_rows:
        cap = max(n_rows, len(point) + len(point) // 2)
        point, robot, nbr = np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(
            cap, np.int64)
        dist, closest, normal = np.empty(cap), np.empty((cap, 2)), np.empty((cap, 2))
    r = 0
    for q in range(len(pi)):
        i, k = pi[q], pk[q]
        r0, dmin = r, np.inf
        for p in range(cstart[i], cstart[i + 1]):
            px, py = pts[p, 0], pts[p, 1]
            d, cx, cy, inside = point_to_polygon(px, py, ea, eb, k)
            point[r], robot[r], nbr[r], dist[r] = p, i, k, d
            closest[r, 0], closest[r, 1] = cx, cy
            normal[r, 0], normal[r, 1] = outward_normal(px, py, cx, cy, d, inside)
            dmin = min(dmin, d)
            r += 1
        if dmin > r_sen[i]:
            r = r0  # not sensed: drop the pair's rows
    return r, (point, robot, nbr, dist, closest, normal)


@numba.njit(nogil=True)  # compiled only into the stamped entry point below
def _robot_rows(body, owner, cstart, cos, sin, poses, body_a, body_b, circumradius, r_sen,
                out):  # pragma: no cover
    """The control points (`World.control_world`) and the robot rows of `sense` into `out`
    (`_rows`), in one call: candidate pairs within the reach (the largest sensing radius plus
    twice the largest circumradius), posed edges, rows."""
    pts = transform_points(body, owner, cos, sin, poses)
    if poses.shape[0] < 2:
        pi = pk = np.empty(0, np.intp)
    else:
        reach = r_sen.max() + 2 * circumradius.max()
        pi, pk = sweep_pairs(poses[:, :2].copy(), reach)
    ea, eb = pose_points(body_a, poses), pose_points(body_b, poses)
    n_rows, out = _rows(pts, cstart, pi, pk, ea, eb, r_sen, out)
    return pts, n_rows, out


def _stamped_entries(stamp: str):
    """`_robot_rows`' and `_wall_rows`' cached entry points; their closures hold `stamp`, a
    hash of the sources they inline (`coord.sim.cache_key`), so an edit of any of them
    recompiles them."""

    @numba.njit(cache=True, nogil=True)
    def robot_rows(body, owner, cstart, cos, sin, poses, body_a, body_b, circumradius, r_sen,
                   out):  # pragma: no cover
        stamp  # noqa: B018 - a closure variable, so part of numba's cache key
        return _robot_rows(body, owner, cstart, cos, sin, poses, body_a, body_b, circumradius,
                           r_sen, out)

    @numba.njit(cache=True, nogil=True)
    def wall_rows(pts, owner, ea, eb, r_sen):  # pragma: no cover
        stamp  # noqa: B018 - a closure variable, so part of numba's cache key
        return _wall_rows(pts, owner, ea, eb, r_sen)

    return robot_rows, wall_rows


def point_pairs(prox: Proximity) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          np.ndarray]:
    """Every row read from both sides: (i, k, d, p_i on R_i, p_k on R_k) for i's control points
    against k, then for k's control points against i (roles swapped). The vertices being
    control points, the smallest d of a pair is the exact polygon distance when they do not
    overlap, and its points are the nearest points."""
    r = prox.neighbor < prox.n_robots  # robot rows only
    if r.all():
        robot, nbr, dist, closest, own = (prox.robot, prox.neighbor, prox.distance,
                                          prox.closest, prox.points[prox.point])
    else:
        robot, nbr, dist, closest = (prox.robot[r], prox.neighbor[r], prox.distance[r],
                                     prox.closest[r])
        own = prox.points[prox.point[r]]
    return (np.r_[robot, nbr], np.r_[nbr, robot], np.r_[dist, dist], np.vstack([own, closest]),
            np.vstack([closest, own]))


def user_pairs(world: World) -> tuple[np.ndarray, ...]:
    """The exact nearest pair of every robot and the user's disc, for robots whose boundary is
    within their sensing radius of it: (robot, signed distance |p - c| - radius, p on the
    robot's boundary, q on the circle, unit normal from q toward p). The control-point rows of
    `sense` miss a disc touching an edge between control points; this pair does not."""
    user = world.user
    if user is None:
        e = np.empty(0)
        return (e.astype(np.int64), e, np.empty((0, 2)), np.empty((0, 2)), np.empty((0, 2)))
    c = np.asarray(user.position, float)
    ea, eb = world.shapes.world_edges(world.poses)
    q = closest_points(np.tile(c, (world.n, 1)), np.arange(world.n), ea, eb)
    rel = q.closest - c
    norm = np.hypot(rel[:, 0], rel[:, 1])
    normal = np.where(norm[:, None] > 1e-12, rel / np.maximum(norm, 1e-12)[:, None], [1.0, 0.0])
    d = np.where(q.inside, -q.distance, norm) - user.radius  # centre inside: overlapping
    keep = np.flatnonzero(d <= world.sensing_radius)
    return (keep.astype(np.int64), d[keep], q.closest[keep],
            c + user.radius * normal[keep], normal[keep])


_ROBOT_ROWS, _WALL_ROWS = _stamped_entries(sources_stamp(inlined_sources(__name__)))
