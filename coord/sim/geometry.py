"""Polygons in their body frame, poses, control points and posed edges.

A robot's shape is a simple polygon (convex or not) given by vertices relative to its reference
point; a pose is (x, y, phi) in the world frame. Point-to-polygon queries are in
`coord.sim.point_queries`; FCL is used only in `coord.sim.collision`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
import shapely

from coord.errors import CoordError


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (-pi, pi] (an array of a's shape; 0-d for a number)."""
    arr = np.asarray(a, dtype=float)
    return _wrap_many(arr.ravel()).reshape(arr.shape)


@numba.njit(cache=True, nogil=True)
def wrap(a: float) -> float:  # pragma: no cover
    """One angle wrapped to (-pi, pi]: pi - ((pi - a) mod 2 pi), the mod taking the sign of
    2 pi (Python's and numpy's float mod alike)."""
    two_pi = 2.0 * np.pi
    w = np.pi - (np.pi - a) % two_pi
    return w + two_pi if w <= -np.pi else w


@numba.njit(cache=True, nogil=True)
def _wrap_many(a):  # pragma: no cover
    out = np.empty_like(a)
    for k in range(len(a)):
        out[k] = wrap(a[k])
    return out


def rotation(phi: np.ndarray | float) -> np.ndarray:
    """Rotation matrices R(phi), shape (..., 2, 2)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def transform(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Body-frame points (M, 2) to the world frame under one pose (x, y, phi)."""
    return points @ rotation(pose[2]).T + pose[:2]


def transform_many(points: np.ndarray, owner: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Body-frame points (P, 2), each owned by robot `owner[p]`, to the world frame (numpy's
    cos and sin, once per pose)."""
    poses = np.asarray(poses, dtype=np.float64)
    return transform_points(np.asarray(points, dtype=np.float64), np.asarray(owner),
                           np.cos(poses[:, 2]), np.sin(poses[:, 2]), poses)


@numba.njit(cache=True, nogil=True)
def transform_points(points, owner, cos, sin, poses):  # pragma: no cover
    """`transform_many` given the cos and sin of every pose's angle."""
    out = np.empty((points.shape[0], 2))
    for p in range(points.shape[0]):
        i, x, y = owner[p], points[p, 0], points[p, 1]
        out[p, 0] = cos[i] * x - sin[i] * y + poses[i, 0]
        out[p, 1] = sin[i] * x + cos[i] * y + poses[i, 1]
    return out


@dataclass(frozen=True, eq=False)
class Polygon:
    """A simple polygon, counter-clockwise vertices (M, 2) in the body frame."""

    vertices: np.ndarray
    convex: bool = field(init=False)
    area: float = field(init=False)
    circumradius: float = field(init=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        e = np.roll(v, -1, axis=0) - v
        cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
        object.__setattr__(self, "convex", bool(np.all(cross >= -1e-12 * np.abs(cross).max())))
        object.__setattr__(self, "area", float(0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1)
                                                            - np.roll(v[:, 0], -1) * v[:, 1])))
        object.__setattr__(self, "circumradius", float(np.max(np.hypot(v[:, 0], v[:, 1]))))

    @classmethod
    def from_vertices(cls, vertices, *, file: str | None = None, field: str | None = None) -> Polygon:
        """Validate vertices given in any order of traversal and normalize them to CCW."""
        v = _validated(vertices, file=file, field=field)
        if _signed_area(v) < 0:
            v = v[::-1].copy()
        return cls(v)

    @property
    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Edge start and end points, each (M, 2), in the body frame."""
        return self.vertices, np.roll(self.vertices, -1, axis=0)

    def to_shapely(self, pose: np.ndarray | None = None) -> shapely.Polygon:
        v = self.vertices if pose is None else transform(self.vertices, np.asarray(pose, float))
        return shapely.Polygon(v)


def _signed_area(v: np.ndarray) -> float:
    return float(0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))


def _validated(vertices, *, file: str | None, field: str | None) -> np.ndarray:
    def fail(problem: str):
        raise CoordError(problem, file=file, field=field)

    try:
        v = np.asarray(vertices, dtype=float)
    except (TypeError, ValueError):
        fail("vertices must be a list of [x, y] number pairs")
    if v.ndim != 2 or v.shape[1] != 2:
        fail("vertices must be a list of [x, y] number pairs")
    if len(v) < 3:
        fail(f"a polygon needs at least 3 vertices, got {len(v)}")
    if not np.all(np.isfinite(v)):
        fail("vertices must be finite numbers")
    scale = max(float(np.abs(v).max()), 1.0)
    gaps = np.hypot(*(v[:, None, :] - v[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(gaps, np.inf)
    if gaps.min() <= 1e-9 * scale:
        i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
        fail(f"duplicate vertices at positions {min(i, j)} and {max(i, j)}: {v[i].tolist()}")
    if shapely.MultiPoint(v).convex_hull.area <= 1e-12 * scale**2:
        fail("the polygon has zero area (all vertices on one line)")
    poly = shapely.Polygon(v)
    if not poly.is_valid:
        fail(f"the polygon intersects itself ({shapely.is_valid_reason(poly)})")
    return v


def regular_polygon(sides: int, circumradius: float, phase: float = 0.0) -> Polygon:
    """Regular polygon centred on its reference point, first vertex at angle `phase`."""
    if sides < 3:
        raise CoordError(f"a regular polygon needs at least 3 sides, got {sides}")
    if not circumradius > 0:
        raise CoordError(f"circumradius must be positive, got {circumradius}")
    a = phase + 2.0 * np.pi * np.arange(sides) / sides
    return Polygon(circumradius * np.stack([np.cos(a), np.sin(a)], axis=1))


def rectangle(width: float, height: float) -> Polygon:
    """Axis-aligned rectangle width x height centred on its reference point."""
    if not (width > 0 and height > 0):
        raise CoordError(f"rectangle sides must be positive, got {width} x {height}")
    w, h = width / 2.0, height / 2.0
    return Polygon(np.array([[-w, -h], [w, -h], [w, h], [-w, h]]))


MAX_EDGE_POINTS = 1000  # control points per edge


def control_points(polygon: Polygon, edge_points: str | float = "none") -> np.ndarray:
    """Body-frame control points: every vertex, plus edge points.

    edge_points: "none", "midpoints", or a spacing in metres (points evenly spread on each edge,
    as many as fit at that spacing, endpoints excluded).
    """
    a, b = polygon.edges
    pts = [a]
    if edge_points == "midpoints":
        pts.append(0.5 * (a + b))
    elif isinstance(edge_points, (int, float)) and not isinstance(edge_points, bool):
        if not edge_points > 0:
            raise CoordError(f"edge point spacing must be positive, got {edge_points}")
        for p, q in zip(a, b):
            k = np.floor(np.hypot(*(q - p)) / edge_points)
            if not k <= MAX_EDGE_POINTS:
                raise CoordError(f"spacing {edge_points} m puts {k:.3g} points on an edge; "
                                 f"at most {MAX_EDGE_POINTS}", field="edge_points")
            k = int(k)
            if k >= 2:
                t = np.arange(1, k)[:, None] / k
                pts.append(p + t * (q - p))
    elif edge_points != "none":
        raise CoordError(f"edge_points must be 'none', 'midpoints' or a spacing, got {edge_points!r}")
    return np.concatenate(pts, axis=0)


def density(polygons: list[Polygon], area_total: float) -> float:
    """Density of target poses rho = sum S_i / S_tot (paper Sec. III-A)."""
    return float(sum(p.area for p in polygons) / area_total)


class PolygonSet:
    """Edges of many polygons padded to a common count, posed together in one numpy call.

    Padding edges are zero-length at the polygon's first vertex, so they change neither
    distances nor the crossing-number inside test.
    """

    def __init__(self, polygons: list[Polygon]):
        self.polygons = list(polygons)
        self.n_edges = np.array([len(p.vertices) for p in self.polygons])
        e = int(self.n_edges.max())
        a = np.empty((len(self.polygons), e, 2))
        b = np.empty_like(a)
        for i, p in enumerate(self.polygons):
            pa, pb = p.edges
            m = len(pa)
            a[i, :m], b[i, :m] = pa, pb
            a[i, m:], b[i, m:] = pa[0], pa[0]
        self.body_a, self.body_b = a, b
        self.circumradius = np.array([p.circumradius for p in self.polygons])

    def world_edges(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Edge endpoints (N, E, 2) of every polygon posed at poses (N, 3)."""
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        return pose_points(self.body_a, poses), pose_points(self.body_b, poses)


@numba.njit(cache=True, nogil=True)
def pose_points(body: np.ndarray, poses: np.ndarray) -> np.ndarray:  # pragma: no cover
    """Points (N, E, 2), E per robot, from body to world frame under poses (N, 3)."""
    out = np.empty_like(body)
    for i in range(body.shape[0]):
        c, s = np.cos(poses[i, 2]), np.sin(poses[i, 2])
        for e in range(body.shape[1]):
            x, y = body[i, e, 0], body[i, e, 1]
            out[i, e, 0] = c * x - s * y + poses[i, 0]
            out[i, e, 1] = s * x + c * y + poses[i, 1]
    return out


def candidate_pairs(centres: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, k), i != k, whose centres lie within `reach`, sorted by i then k."""
    from scipy.spatial import cKDTree  # imported here: most episodes never need it (~0.3 s)

    if len(centres) < 2:
        return np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp)
    pairs = cKDTree(centres).query_pairs(reach, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    k = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((k, i))
    return i[order].astype(np.intp), k[order].astype(np.intp)
