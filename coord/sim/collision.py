"""Collision and distance queries between posed polygon robots, static walls and a circular user.

The one module that talks to python-fcl. All FCL objects are built once; `set_poses` only
records the poses: the objects a query needs are posed lazily, on first use after a move.

Conventions
- Distances are signed. Separated: the Euclidean distance, nearest points (world frame) on the
  two boundaries. Overlapping: <= 0, minus the penetration depth for convex shapes, the most
  negative over convex piece pairs otherwise (then only the sign means much); the points are
  then FCL's penetration witness points.
- A pair collides iff its distance is <= TOUCH_TOL (1e-12): touching counts as colliding, and
  `any_collision()` equals `min_distance() <= TOUCH_TOL`.
- Contacts are `Contact(a, b, kind)`: robot a with robot b (a < b), wall b or the user (b = 0).
  The user takes part once `set_poses` has given it a position.

The shapes in FCL, and the python-fcl 0.7 findings behind them
- Separation: each polygon is a flat BVHModel of its constrained Delaunay triangles (z = 0),
  the user's centre a one-point mesh. Mesh distance is exact (closed-form triangle distance)
  and 0 on overlap. libccd GJK distance between Convex prisms is not: ~1 pair in 1e4 comes out
  several % too large (cf. FCL #508; far more often when prism heights differ), and python-
  fcl's `DistanceRequest(gjk_solver_type=...)` lands in the C++ `rel_err` argument, so the
  INDEP solver cannot be chosen. GJK distance to an fcl.Cylinder errs by up to ~5e-5.
- Penetration depth: convex pieces (the triangles greedily merged; an fcl.Convex acts as the
  hull of its vertices) as Convex prisms of one half-height, at least every diameter (a lower
  one lets EPA resolve the overlap along z); the user is then a vertical segment.
- Broadphase: DynamicAABBTreeCollisionManagers of thin prisms of the robots' convex hulls,
  inflated by _PAD (update() after every move: a stale tree misses collisions), and of the
  walls' prisms (baked into world coordinates: tight boxes). A rotated object's box is a cube
  of half-size `aabb_radius`, half its 3D local diagonal, so tall prisms get huge boxes. FCL
  collide only filters: GST_INDEP misses ~0.1 % of real overlaps and libccd some exact touches
  (the padding covers those); the mesh distance decides. Callbacks get fresh wrapper objects;
  the owner is found from the geometry in the contact FCL reports.

Timings (one thread, best of repeats, the ranges spanning convex-only and half non-convex
swarms; 3-7-gons of circumradius 0.5 on a grid of spacing 1.1, no overlap, a wall, the user;
up to ~1.7x slower while the machine was shared with other jobs), each after a set_poses:
  N = 20: set_poses 35 us, colliding_pairs / any_collision 60-100 us, min_distance 140-180 us.
  N = 50: set_poses 70 us, colliding_pairs / any_collision 130-300 us, min_distance 190-290 us.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import fcl
import numpy as np
import shapely

from coord.sim import clearance
from coord.sim.convex_pieces import ccw_vertices, convex_pieces, triangles
from coord.sim.geometry import Polygon, transform

TOUCH_TOL = 1e-12  # a pair at most this far apart collides
_PAD = 1e-5  # proxy inflation (m), so the collide filter cannot miss touching pairs
_USER_PAD = 1e-4  # the same for the user's cylinder
Kind = Literal["robot", "wall", "user"]
_KINDS: tuple[Kind, ...] = ("robot", "wall", "user")


class Contact(NamedTuple):
    """Robot `a` touches or overlaps robot `b` (a < b), wall `b`, or the user (b = 0)."""

    a: int
    b: int
    kind: Kind


def _prism(v: np.ndarray, half_height: float) -> fcl.Convex:
    """Convex CCW polygon (M, 2) extruded to z in [-h, h], faces outward."""
    m = len(v)
    z = np.full((m, 1), half_height)
    faces = [m, *range(m - 1, -1, -1), m, *range(m, 2 * m)]
    for i in range(m):
        faces += [4, i, (i + 1) % m, m + (i + 1) % m, m + i]
    return fcl.Convex(np.vstack([np.hstack([v, -z]), np.hstack([v, z])]), m + 2, np.array(faces))


def _mesh(tris: list[np.ndarray]) -> fcl.CollisionObject:
    """Flat triangle mesh at z = 0 from triangles (3, 2)."""
    verts = np.vstack([np.hstack([t, np.zeros((3, 1))]) for t in tris])
    model = fcl.BVHModel()
    model.beginModel(len(tris), len(verts))
    model.addSubModel(verts, np.arange(len(verts)).reshape(-1, 3))
    model.endModel()
    return fcl.CollisionObject(model)


def _flat(poly: shapely.Polygon) -> fcl.CollisionObject:
    return _mesh([np.asarray(t.exterior.coords)[:3] for t in triangles(poly)])


def _diameter(v: np.ndarray) -> float:
    return float(np.max(np.hypot(*(v[:, None] - v[None]).transpose(2, 0, 1))))


def _quat(phi: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * phi), 0.0, 0.0, math.sin(0.5 * phi))


class CollisionWorld:
    """Robots (posed every step), static walls and an optional circular user, all in FCL."""

    def __init__(self, robots: list[Polygon], walls: list[tuple[Polygon, np.ndarray]] | None = None,
                 user_radius: float | None = None):
        if not robots:
            raise ValueError("a CollisionWorld needs at least one robot")
        self.n, self.user_radius = len(robots), user_radius
        shapes = [r.to_shapely() for r in robots]
        self._wall_shapes = [shapely.Polygon(transform(p.vertices, np.asarray(q, float)))
                             for p, q in walls or []]  # walls baked into world coordinates
        wall_parts = [convex_pieces(w) for w in self._wall_shapes]
        h = max([1.0, 2.0 * (user_radius or 0.0)] + [_diameter(r.vertices) for r in robots]
                + [_diameter(v) for parts in wall_parts for v in parts])  # one for all prisms
        self._owner: dict[int, tuple[Kind, int]] = {}
        self._proxy = [self._object(_prism(ccw_vertices(s.convex_hull.buffer(_PAD, join_style="mitre")),
                                           0.05 * _diameter(r.vertices)), "robot", i)
                       for i, (r, s) in enumerate(zip(robots, shapes))]
        self._robots = fcl.DynamicAABBTreeCollisionManager()
        self._robots.registerObjects(self._proxy)
        self._robots.setup()
        self._objs = {False: [[_flat(s)] for s in shapes],  # robot i's objects, posed lazily
                      True: [[fcl.CollisionObject(_prism(v, h)) for v in convex_pieces(s)]
                             for s in shapes]}
        self._wall_objs = {False: [[_flat(w)] for w in self._wall_shapes],
                           True: [[self._object(_prism(v, h), "wall", w) for v in parts]
                                  for w, parts in enumerate(wall_parts)]}
        self._walls = fcl.DynamicAABBTreeCollisionManager()
        if wall_parts:
            self._walls.registerObjects([o for parts in self._wall_objs[True] for o in parts])
            self._walls.setup()
        self._user_xy = None
        if user_radius is not None:
            self._user = self._object(fcl.Cylinder(user_radius + _USER_PAD, 2 * h), "user", 0)
            axis = fcl.Convex(np.array([[0.0, 0.0, -h], [0.0, 0.0, h]]), 0, np.zeros(0, int))
            self._user_objs = {False: [_mesh([np.zeros((3, 2))])],  # its centre
                               True: [fcl.CollisionObject(axis)]}
        lo, hi = (np.array([f(r.vertices, axis=0) for r in robots]) for f in (np.min, np.max))
        centre = 0.5 * (lo + hi)  # body-frame bounding circles
        self._rho = np.array([np.hypot(*(r.vertices - c).T).max() for r, c in zip(robots, centre)])
        m = max(len(r.vertices) for r in robots)  # vertices padded by repeating the first
        body = np.array([np.vstack([r.vertices, np.repeat(r.vertices[:1], m - len(r.vertices), 0),
                                    c]) for r, c in zip(robots, centre)])  # last: the centre
        self._body_x, self._body_y = body[..., 0].copy(), body[..., 1].copy()
        self._nv = np.array([len(r.vertices) for r in robots], np.int64)
        ring = [np.asarray(w.exterior.coords)[:-1] for w in self._wall_shapes]
        mw = max([len(v) for v in ring], default=1)
        self._wall_xy = (np.array([np.pad(v[:, 0], (0, mw - len(v)), mode="edge") for v in ring]
                                  ).reshape(len(ring), mw),
                         np.array([np.pad(v[:, 1], (0, mw - len(v)), mode="edge") for v in ring]
                                  ).reshape(len(ring), mw),
                         np.array([len(v) for v in ring], np.int64))
        self._creq = fcl.CollisionRequest()
        self._mesh_req, self._epa_req = fcl.DistanceRequest(True), fcl.DistanceRequest(True, True)
        self._t = np.zeros(3)
        self.set_poses(np.zeros((self.n, 3)))

    def _object(self, geom: fcl.CollisionGeometry, kind: Kind, index: int) -> fcl.CollisionObject:
        """An object whose owner callbacks can recover from its (unique) geometry."""
        obj = fcl.CollisionObject(geom)
        self._owner[id(geom)] = (kind, index)
        return obj

    def set_poses(self, poses: np.ndarray, user_xy: np.ndarray | None = None) -> None:
        """Move all robots to poses (N, 3) and, if given (and there is a user), the user's
        centre to user_xy (2,)."""
        poses = np.array(poses, dtype=float)
        if poses.shape != (self.n, 3):
            raise ValueError(f"poses must have shape ({self.n}, 3), got {poses.shape}")
        self._poses, self._posed, self._proxies_posed = poses, set(), False
        if user_xy is not None and self.user_radius is not None:
            self._user_xy = np.array(user_xy, dtype=float).reshape(2)
            for obj in (self._user, *self._user_objs[False], *self._user_objs[True]):
                obj.setTranslation(np.array([*self._user_xy, 0.0]))

    def _parts(self, kind: Kind, b: int, pieces: bool) -> list[fcl.CollisionObject]:
        """Robot b's / wall b's / the user's mesh (pieces=False) or convex prisms (True)."""
        if kind == "wall":
            return self._wall_objs[pieces][b]
        if kind == "user":
            return self._user_objs[pieces]
        objs = self._objs[pieces][b]
        if (b, pieces) not in self._posed:
            x, y, phi = self._poses[b].tolist()
            q, t = _quat(phi), np.array([x, y, 0.0])
            for obj in objs:
                obj.setQuatRotation(q)
                obj.setTranslation(t)
            self._posed.add((b, pieces))
        return objs

    def _on_collide(self, o1: fcl.CollisionObject, o2: fcl.CollisionObject, data: tuple) -> bool:
        """Broadphase callback: proxies FCL finds colliding are decided by the mesh distance."""
        found, stop = data
        res = fcl.CollisionResult()
        if not fcl.collide(o1, o2, self._creq, res):
            return False
        e1, e2 = (self._owner[id(g)] for g in (res.contacts[0].o1, res.contacts[0].o2))
        if e1[0] != "robot":
            e1, e2 = e2, e1
        (_, a), (kind, b) = e1, e2
        contact = Contact(min(a, b), max(a, b), kind) if kind == "robot" else Contact(a, b, kind)
        if contact in found:
            return False
        reach = TOUCH_TOL + (self.user_radius if kind == "user" else 0.0)
        if fcl.distance(self._parts("robot", a, False)[0], self._parts(kind, b, False)[0],
                        self._mesh_req) > reach:
            return False
        found.add(contact)
        return stop

    def _pose_proxies(self) -> None:
        """Move the broadphase proxies to the current poses (only the collide queries use
        them, so `set_poses` leaves this to the first of those after a move)."""
        if self._proxies_posed:
            return
        t = self._t
        for obj, (x, y, phi) in zip(self._proxy, self._poses.tolist()):
            obj.setQuatRotation(_quat(phi))
            t[0], t[1] = x, y
            obj.setTranslation(t)
        self._robots.update()
        self._proxies_posed = True

    def _collide(self, stop: bool) -> set[Contact]:
        self._pose_proxies()
        found: set[Contact] = set()
        self._robots.collide((found, stop), self._on_collide)
        if self._wall_shapes and not (stop and found):
            self._robots.collide(self._walls, (found, stop), self._on_collide)
        if self._user_xy is not None and not (stop and found):
            self._robots.collide(self._user, (found, stop), self._on_collide)
        return found

    def colliding_pairs(self) -> list[Contact]:
        """All contacts, sorted: robot pairs, then robot-wall, then robot-user."""
        return sorted(self._collide(False), key=lambda c: (_KINDS.index(c.kind), c.a, c.b))

    def any_collision(self) -> bool:
        """Whether any robot touches another robot, a wall or the user (stops at the first)."""
        return bool(self._collide(True))

    def _distance(self, a: int, kind: Kind, b: int) -> tuple[float, np.ndarray, np.ndarray]:
        res = fcl.DistanceResult()
        d = fcl.distance(self._parts("robot", a, False)[0], self._parts(kind, b, False)[0],
                         self._mesh_req, res)
        p, q = res.nearest_points[0][:2], res.nearest_points[1][:2]
        if d <= TOUCH_TOL:  # the meshes overlap: depth from the convex prisms (EPA)
            for pa in self._parts("robot", a, True):
                for pb in self._parts(kind, b, True):
                    res = fcl.DistanceResult()
                    e = fcl.distance(pa, pb, self._epa_req, res)
                    if e < d:
                        d, p, q = e, res.nearest_points[0][:2], res.nearest_points[1][:2]
        if kind != "user":
            return d, p, q
        gap = float(np.hypot(*(p - q)))  # q is the user's centre: move it onto the circle
        return d - self.user_radius, p, (q + (p - q) * (self.user_radius / gap) if gap else q)

    def distance(self, i: int, j: int) -> tuple[float, np.ndarray, np.ndarray]:
        """Signed distance between robots i and j, nearest points on i and on j (world)."""
        return self._distance(i, "robot", j)

    def wall_distance(self, i: int, w: int) -> tuple[float, np.ndarray, np.ndarray]:
        """Signed distance between robot i and wall w, nearest points on each."""
        return self._distance(i, "wall", w)

    def user_distance(self, i: int) -> tuple[float, np.ndarray, np.ndarray]:
        """Signed distance between robot i and the user circle, nearest points on each."""
        if self._user_xy is None:
            raise ValueError("the user has no position (pass user_xy to set_poses)")
        return self._distance(i, "user", 0)

    def min_distance(self) -> float:
        """Smallest signed distance over robot-robot, robot-wall and robot-user pairs: FCL's,
        over the pairs `clearance.candidates` cannot prove farther apart than the nearest.
        inf if there is no pair."""
        if self.n < 2 and not self._wall_shapes and self._user_xy is None:
            return math.inf
        user = (np.empty(0) if self._user_xy is None
                else np.array([*self._user_xy, self.user_radius]))
        a, b, kind = clearance.candidates(self._poses, self._body_x, self._body_y, self._nv,
                                          self._rho, *self._wall_xy, user)
        return min(self._distance(i, _KINDS[k], j)
                   [0] for i, j, k in zip(a.tolist(), b.tolist(), kind.tolist()))

    def min_user_distance(self) -> float:
        """Smallest signed distance from any robot to the user: FCL's, over the robots
        `clearance.user_candidates` cannot prove farther from it than the nearest."""
        if self._user_xy is None:
            raise ValueError("the user has no position (pass user_xy to set_poses)")
        user = np.array([*self._user_xy, self.user_radius])
        picked = clearance.user_candidates(self._poses, self._body_x, self._body_y, self._nv,
                                           user)
        return min(self._distance(i, "user", 0)[0] for i in picked.tolist())
