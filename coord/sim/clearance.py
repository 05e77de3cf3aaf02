"""The compiled narrow phase that picks which pairs FCL must measure for the smallest clearance.

`candidates` gives every robot-robot, robot-wall and robot-user slot a lower bound (the gap of
bounding circles) and, in the order of those bounds, the exact distance between the posed
boundaries: the smallest point-to-segment distance between the two polygons' vertices and
edges, clipped to 0 where edges cross or one polygon holds the other (for the user, the
centre's distance to the robot's boundary less its radius). It returns the slots within
`MARGIN` of the smallest such distance. Every other slot is proved farther apart than the
nearest one by more than any rounding of either computation (about 1e-15 m here), so the
smallest FCL distance over the returned slots is the smallest over all slots: FCL stays the
authority on every clearance and every collision, this only skips the pairs it proves apart.
"""

from __future__ import annotations

import math

import numba
import numpy as np

MARGIN = 1e-9  # [m] slots within this of the nearest are measured by FCL


@numba.njit(cache=True, nogil=True)
def _segment_distance2(px, py, ax, ay, bx, by):  # pragma: no cover
    """Squared distance from (px, py) to the segment a-b."""
    ux, uy = bx - ax, by - ay
    den = ux * ux + uy * uy
    t = 0.0
    if den > 0.0:
        t = min(max(((px - ax) * ux + (py - ay) * uy) / den, 0.0), 1.0)
    dx, dy = px - (ax + t * ux), py - (ay + t * uy)
    return dx * dx + dy * dy


@numba.njit(cache=True, nogil=True)
def _side(ax, ay, bx, by, px, py):  # pragma: no cover
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@numba.njit(cache=True, nogil=True)
def _cross(ax, ay, bx, by, cx, cy, dx, dy):  # pragma: no cover
    """Whether segments a-b and c-d share a point (touching and collinear overlap count)."""
    d1, d2 = _side(cx, cy, dx, dy, ax, ay), _side(cx, cy, dx, dy, bx, by)
    d3, d4 = _side(ax, ay, bx, by, cx, cy), _side(ax, ay, bx, by, dx, dy)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and (
            (d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)):
        return True
    return d1 == 0.0 or d2 == 0.0 or d3 == 0.0 or d4 == 0.0  # touching: let FCL decide


@numba.njit(cache=True, nogil=True)
def _inside(px, py, xs, ys, n):  # pragma: no cover
    """Crossing-number test of (px, py) against the polygon xs[:n], ys[:n]."""
    inside = False
    for e in range(n):
        ax, ay, bx, by = xs[e], ys[e], xs[(e + 1) % n], ys[(e + 1) % n]
        if (ay > py) != (by > py) and ax + (py - ay) * (bx - ax) / (by - ay) > px:
            inside = not inside
    return inside


@numba.njit(cache=True, nogil=True)
def _point_distance(px, py, xs, ys, n):  # pragma: no cover
    """Distance from (px, py) to the boundary of polygon xs[:n], ys[:n]."""
    best = np.inf
    for e in range(n):
        best = min(best, _segment_distance2(px, py, xs[e], ys[e], xs[(e + 1) % n],
                                            ys[(e + 1) % n]))
    return math.sqrt(best)


@numba.njit(cache=True, nogil=True)
def boundary_distance(xa, ya, na, xb, yb, nb):  # pragma: no cover
    """Distance between the boundaries of two simple polygons (vertices xa[:na], ya[:na] and
    xb[:nb], yb[:nb]), 0 if their edges meet or one holds the other."""
    best = np.inf
    for e in range(na):
        ax, ay, bx, by = xa[e], ya[e], xa[(e + 1) % na], ya[(e + 1) % na]
        for f in range(nb):
            cx, cy, dx, dy = xb[f], yb[f], xb[(f + 1) % nb], yb[(f + 1) % nb]
            if _cross(ax, ay, bx, by, cx, cy, dx, dy):
                return 0.0
            best = min(best, _segment_distance2(ax, ay, cx, cy, dx, dy),
                       _segment_distance2(cx, cy, ax, ay, bx, by))
    if _inside(xa[0], ya[0], xb, yb, nb) or _inside(xb[0], yb[0], xa, ya, na):
        return 0.0
    return math.sqrt(best)


@numba.njit(cache=True, nogil=True)
def _user_distance(x, y, n, ux, uy, ur):  # pragma: no cover
    if _inside(ux, uy, x, y, n):
        return 0.0
    return max(_point_distance(ux, uy, x, y, n) - ur, 0.0)


@numba.njit(cache=True, nogil=True)
def candidates(poses, body_x, body_y, nv, rho, slot_a, slot_b, slot_kind, wx, wy, wn,
               user):  # pragma: no cover
    """The slots FCL must measure (see the module). poses (N, 3); body_x, body_y (N, M + 1)
    body-frame vertices padded by repetition, the last column the bounding circle's centre,
    of radius rho (N,), nv (N,) vertex counts; slots (a, b, kind 0 robot / 1 wall / 2 user);
    walls' world vertices wx, wy (W, MW) with counts wn; user (x, y, radius) or empty."""
    n, m = body_x.shape[0], body_x.shape[1] - 1
    x, y = np.empty((n, m + 1)), np.empty((n, m + 1))
    for i in range(n):
        c, s = math.cos(poses[i, 2]), math.sin(poses[i, 2])
        for v in range(m + 1):
            x[i, v] = poses[i, 0] + c * body_x[i, v] - s * body_y[i, v]
            y[i, v] = poses[i, 1] + s * body_x[i, v] + c * body_y[i, v]
    n_slots = len(slot_a)
    bound = np.empty(n_slots)
    for k in range(n_slots):
        a, b = slot_a[k], slot_b[k]
        ca, cb = x[a, m], y[a, m]
        if slot_kind[k] == 0:
            bound[k] = math.hypot(x[b, m] - ca, y[b, m] - cb) - rho[a] - rho[b]
        elif slot_kind[k] == 1:
            d = _point_distance(ca, cb, wx[b], wy[b], wn[b])
            bound[k] = (-d if _inside(ca, cb, wx[b], wy[b], wn[b]) else d) - rho[a]
        else:
            bound[k] = math.hypot(user[0] - ca, user[1] - cb) - rho[a] - user[2]
    exact = np.full(n_slots, np.inf)
    best = np.inf
    for k in np.argsort(bound):
        if bound[k] > best + MARGIN:
            break  # every later slot is farther apart than the nearest one
        a, b = slot_a[k], slot_b[k]
        if slot_kind[k] == 0:
            exact[k] = boundary_distance(x[a], y[a], nv[a], x[b], y[b], nv[b])
        elif slot_kind[k] == 1:
            exact[k] = boundary_distance(x[a], y[a], nv[a], wx[b], wy[b], wn[b])
        else:
            exact[k] = _user_distance(x[a], y[a], nv[a], user[0], user[1], user[2])
        best = min(best, exact[k])
    return np.flatnonzero(exact <= best + MARGIN)


@numba.njit(cache=True, nogil=True)
def user_candidates(poses, body_x, body_y, nv, user):  # pragma: no cover
    """The robots FCL must measure for the smallest robot-user distance."""
    n = body_x.shape[0]
    exact = np.empty(n)
    x, y = np.empty(body_x.shape[1]), np.empty(body_x.shape[1])
    for i in range(n):
        c, s = math.cos(poses[i, 2]), math.sin(poses[i, 2])
        for v in range(nv[i]):
            x[v] = poses[i, 0] + c * body_x[i, v] - s * body_y[i, v]
            y[v] = poses[i, 1] + s * body_x[i, v] + c * body_y[i, v]
        exact[i] = _user_distance(x, y, nv[i], user[0], user[1], user[2])
    return np.flatnonzero(exact <= exact.min() + MARGIN)
