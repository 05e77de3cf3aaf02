"""What the walled-room families (clear_way, room_reconfig) share: walls around a rectangle,
rectangular furniture, and the checks of poses against the room."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import shapely

from coord.sim.geometry import Polygon, rectangle
from coord.sim.scenarios.common import overlapping


def room_walls(room: tuple[float, float, float, float], thickness: float
               ) -> list[tuple[Polygon, np.ndarray]]:
    """Four static wall rectangles just outside the room x0..x1, y0..y1, inner faces on its
    boundary (bottom, top, left, right), with their poses."""
    x0, x1, y0, y1 = room
    t, w, h = thickness, x1 - x0, y1 - y0
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    return [(rectangle(w + 2 * t, t), np.array([cx, y0 - t / 2, 0.0])),
            (rectangle(w + 2 * t, t), np.array([cx, y1 + t / 2, 0.0])),
            (rectangle(t, h), np.array([x0 - t / 2, cy, 0.0])),
            (rectangle(t, h), np.array([x1 + t / 2, cy, 0.0]))]


def room_problems(room: tuple[float, float, float, float], thickness: float
                  ) -> Iterator[tuple[str, str]]:
    x0, x1, y0, y1 = room
    if not (x1 > x0 and y1 > y0):
        yield "room", f"need x_min < x_max and y_min < y_max, got {list(room)}"
    if not thickness > 0:
        yield "wall_thickness", f"must be positive, got {thickness}"


def pose_problems(name: str, polygons: list[Polygon], poses: np.ndarray,
                  room: tuple[float, float, float, float]) -> Iterator[tuple[str, str]]:
    """Poses that overlap each other or leave the room."""
    x0, x1, y0, y1 = room
    inner = shapely.box(x0, y0, x1, y1)
    for i, (p, q) in enumerate(zip(polygons, poses)):
        if not inner.contains(p.to_shapely(q)):
            yield name, f"piece {i} at {list(np.round(q, 3))} is not inside the room {list(room)}"
            return
    if overlapping(polygons, poses):
        yield name, "two pieces overlap"


def furniture(sizes: list[tuple[float, float]]) -> list[Polygon]:
    return [rectangle(w, h) for w, h in sizes]
