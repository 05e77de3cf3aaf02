"""Posed polygons by shapely, an oracle independent of coord's geometry (for the tests)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import shapely


def posed_shapes(polygons, poses) -> list:
    """shapely polygons of `polygons` (coord Polygons) at `poses` (x, y, phi)."""
    out = []
    for poly, (x, y, phi) in zip(polygons, poses):
        v = np.asarray(poly.vertices)
        c, s = math.cos(phi), math.sin(phi)
        out.append(shapely.Polygon(np.column_stack([c * v[:, 0] - s * v[:, 1] + x,
                                                    s * v[:, 0] + c * v[:, 1] + y])))
    return out


def min_gap(shapes) -> float:
    """Smallest distance between any two of `shapes`."""
    return min(a.distance(b) for a, b in itertools.combinations(shapes, 2))
