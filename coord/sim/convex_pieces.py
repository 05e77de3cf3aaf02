"""A simple polygon cut into convex pieces (shapely): the triangles of a constrained Delaunay
triangulation, merged greedily while their union stays convex. FCL's penetration depth and
CBF-MPC's duality-based distance work on convex pieces."""

from __future__ import annotations

import numpy as np
import shapely


def triangles(poly: shapely.Polygon) -> list[shapely.Polygon]:
    """Constrained Delaunay triangles of a simple polygon (those inside it)."""
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
    return [t for t in tris if poly.contains(t.representative_point())]


def convex_pieces(poly: shapely.Polygon) -> list[np.ndarray]:
    """Convex pieces (CCW vertices, (M, 2) each) whose union is the simple polygon `poly`."""
    hull = poly.convex_hull
    if hull.area - poly.area <= 1e-12 * hull.area:
        return [ccw_vertices(hull)]
    pieces, a = triangles(poly), 0
    corners = [set(p.exterior.coords) for p in pieces]
    while a < len(pieces):  # grow piece a by neighbours while it stays convex, then move on
        for b in range(a + 1, len(pieces)):
            shared = len(corners[a] & corners[b]) > 1  # a common edge is possible
            union = _convex_union(pieces[a], pieces[b]) if shared else None
            if union is not None:
                pieces[a], corners[a] = union, corners[a] | corners[b]
                del pieces[b], corners[b]
                break
        else:
            a += 1
    return [ccw_vertices(p) for p in pieces]


def _convex_union(p: shapely.Polygon, q: shapely.Polygon) -> shapely.Polygon | None:
    """The union of two pieces, if it is one convex polygon."""
    union = p.union(q)
    hull = union.convex_hull
    convex = union.geom_type == "Polygon" and hull.area - union.area <= 1e-9 * hull.area
    return hull if convex else None


def ccw_vertices(p: shapely.Polygon) -> np.ndarray:
    """A shapely polygon's exterior vertices, counter-clockwise, without the closing one."""
    return np.asarray(shapely.orient_polygons(p).exterior.coords)[:-1]
