"""Batched point-to-polygon queries: the distance from points to posed polygons' boundaries,
the closest boundary point, the outward normal and the inside test (compiled)."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

_TINY = 1e-12


@dataclass(frozen=True)
class PointQuery:
    """Result of many point-to-polygon queries, one row each."""

    distance: np.ndarray  # (R,) Euclidean distance to the polygon boundary
    closest: np.ndarray   # (R, 2) closest boundary point
    normal: np.ndarray    # (R, 2) outward unit normal at the point (from closest toward outside)
    inside: np.ndarray    # (R,) bool, the point lies inside the polygon


def closest_points(points: np.ndarray, polygon: np.ndarray, edges_a: np.ndarray,
                   edges_b: np.ndarray) -> PointQuery:
    """Closest boundary point, distance, outward normal and inside flag of each point (R, 2)
    to the posed polygon `polygon[r]`, whose edges are `edges_a/b[polygon[r]]` (N, E, 2)."""
    r = len(points)
    dist, closest, normal = np.empty(r), np.empty((r, 2)), np.empty((r, 2))
    inside = np.empty(r, dtype=np.bool_)
    _closest_many(np.ascontiguousarray(points, dtype=np.float64),
                  np.ascontiguousarray(polygon, dtype=np.int64),
                  np.ascontiguousarray(edges_a), np.ascontiguousarray(edges_b),
                  dist, closest, normal, inside)
    return PointQuery(dist, closest, normal, inside)


@numba.njit(cache=True, nogil=True)
def point_to_polygon(px: float, py: float, ea: np.ndarray, eb: np.ndarray, k: int):
    """(distance, closest x, closest y, inside) of point (px, py) to polygon k with edges
    ea[k], eb[k] (ea, eb (N, E, 2)): nearest point over all segments, and the crossing number
    of a ray toward +x for the inside test (zero-length padding edges count for neither).
    Indexed in place (no slice of ea, eb per query)."""
    best, bx, by = np.inf, 0.0, 0.0
    crossings = 0
    for e in range(ea.shape[1]):
        ax, ay, qx, qy = ea[k, e, 0], ea[k, e, 1], eb[k, e, 0], eb[k, e, 1]
        ux, uy = qx - ax, qy - ay
        den = ux * ux + uy * uy
        num = (px - ax) * ux + (py - ay) * uy
        if den <= _TINY or num <= 0.0:  # t = 0 (a clamped t needs no division)
            cx, cy = ax, ay
        elif num >= den:  # t = 1 (a + u, as a + t u rounds it)
            cx, cy = ax + ux, ay + uy
        else:
            t = min(num / den, 1.0)
            cx, cy = ax + t * ux, ay + t * uy
        d2 = (px - cx) ** 2 + (py - cy) ** 2
        if d2 < best:
            best, bx, by = d2, cx, cy
        if (ay > py) != (qy > py) and ax + (py - ay) * ux / uy > px:
            crossings += 1
    return np.sqrt(best), bx, by, crossings % 2 == 1


@numba.njit(cache=True, nogil=True)
def outward_normal(px: float, py: float, cx: float, cy: float, d: float, inside: bool):
    """Unit normal from the closest boundary point toward the outside, through (px, py)."""
    inv = (-1.0 if inside else 1.0) / max(d, _TINY)
    return (px - cx) * inv, (py - cy) * inv


@numba.njit(cache=True, nogil=True)
def _closest_many(points, polygon, ea, eb, dist, closest, normal, inside):  # pragma: no cover
    for r in range(points.shape[0]):
        px, py, k = points[r, 0], points[r, 1], polygon[r]
        d, cx, cy, ins = point_to_polygon(px, py, ea, eb, k)
        dist[r], closest[r, 0], closest[r, 1], inside[r] = d, cx, cy, ins
        normal[r, 0], normal[r, 1] = outward_normal(px, py, cx, cy, d, ins)
