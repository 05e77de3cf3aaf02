"""The compiled narrow phase that picks which pairs FCL must measure for the smallest clearance.

`candidates` gives the robot-robot, robot-wall and robot-user slots a lower bound (the gap of
bounding circles; robot pairs swept along x, so a dense swarm costs about N, not N^2) and, in
the order of those bounds, the exact distance between the posed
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
def _within(ax, ay, bx, by, px, py):  # pragma: no cover
    """Whether (px, py), on the line through a and b, lies on the segment a-b."""
    return min(ax, bx) <= px <= max(ax, bx) and min(ay, by) <= py <= max(ay, by)


@numba.njit(cache=True, nogil=True)
def _cross(ax, ay, bx, by, cx, cy, dx, dy):  # pragma: no cover
    """Whether segments a-b and c-d share a point (touching and collinear overlap count)."""
    d1, d2 = _side(cx, cy, dx, dy, ax, ay), _side(cx, cy, dx, dy, bx, by)
    d3, d4 = _side(ax, ay, bx, by, cx, cy), _side(ax, ay, bx, by, dx, dy)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and (
            (d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)):
        return True
    return ((d1 == 0.0 and _within(cx, cy, dx, dy, ax, ay))
            or (d2 == 0.0 and _within(cx, cy, dx, dy, bx, by))
            or (d3 == 0.0 and _within(ax, ay, bx, by, cx, cy))
            or (d4 == 0.0 and _within(ax, ay, bx, by, dx, dy)))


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
def _posed(poses, body_x, body_y):  # pragma: no cover
    n, m = body_x.shape
    x, y = np.empty((n, m)), np.empty((n, m))
    for i in range(n):
        c, s = math.cos(poses[i, 2]), math.sin(poses[i, 2])
        for v in range(m):
            x[i, v] = poses[i, 0] + c * body_x[i, v] - s * body_y[i, v]
            y[i, v] = poses[i, 1] + s * body_x[i, v] + c * body_y[i, v]
    return x, y


@numba.njit(cache=True, nogil=True)
def candidates(poses, body_x, body_y, nv, rho, wx, wy, wn, user):  # pragma: no cover
    """The slots FCL must measure (see the module), as arrays (a, b, kind): robot a with
    robot b > a (kind 0), wall b (1) or the user (2, b = 0). poses (N, 3); body_x, body_y
    (N, M + 1) body-frame vertices padded by repetition, the last column the bounding
    circle's centre, of radius rho (N,); nv (N,) vertex counts; the walls' world vertices
    wx, wy (W, MW) with counts wn; user (x, y, radius) or empty.

    Robot pairs come from a sweep along x: an upper bound on the smallest distance (the
    exact distance of the x-neighbours with the smallest circle gap) limits how far apart
    two centres of a pair that could be nearer may lie."""
    x, y = _posed(poses, body_x, body_y)
    n, m = x.shape[0], x.shape[1] - 1
    cx, cy = x[:, m], y[:, m]
    order = np.argsort(cx)
    upper = np.inf
    if n > 1:
        k, gap = 0, np.inf
        for a in range(n - 1):
            i, j = order[a], order[a + 1]
            g = math.hypot(cx[j] - cx[i], cy[j] - cy[i]) - rho[i] - rho[j]
            if g < gap:
                k, gap = a, g
        i, j = order[k], order[k + 1]
        upper = boundary_distance(x[i], y[i], nv[i], x[j], y[j], nv[j])
    limit = upper + MARGIN
    reach = limit + 2.0 * rho.max()  # centres farther apart along x: a larger circle gap
    bounds, sa, sb, sk = [0.0], [0], [0], [0]  # typed by their first items, dropped below
    for a in range(n):
        i = order[a]
        for b in range(a + 1, n):
            j = order[b]
            if cx[j] - cx[i] > reach:
                break
            g = math.hypot(cx[j] - cx[i], cy[j] - cy[i]) - rho[i] - rho[j]
            if g <= limit:
                bounds.append(g)
                sa.append(min(i, j))
                sb.append(max(i, j))
                sk.append(0)
    for i in range(n):
        for w in range(len(wn)):
            d = _point_distance(cx[i], cy[i], wx[w], wy[w], wn[w])
            g = (-d if _inside(cx[i], cy[i], wx[w], wy[w], wn[w]) else d) - rho[i]
            if g <= limit:
                bounds.append(g)
                sa.append(i)
                sb.append(w)
                sk.append(1)
        if len(user):
            g = math.hypot(user[0] - cx[i], user[1] - cy[i]) - rho[i] - user[2]
            if g <= limit:
                bounds.append(g)
                sa.append(i)
                sb.append(0)
                sk.append(2)
    bound = np.array(bounds[1:])
    exact = np.full(len(bound), np.inf)
    best = np.inf
    for k in np.argsort(bound):
        if bound[k] > best + MARGIN:
            break  # every later slot is farther apart than the nearest one
        a, b = sa[k + 1], sb[k + 1]
        if sk[k + 1] == 0:
            exact[k] = boundary_distance(x[a], y[a], nv[a], x[b], y[b], nv[b])
        elif sk[k + 1] == 1:
            exact[k] = boundary_distance(x[a], y[a], nv[a], wx[b], wy[b], wn[b])
        else:
            exact[k] = _user_distance(x[a], y[a], nv[a], user[0], user[1], user[2])
        best = min(best, exact[k])
    picked = np.flatnonzero(exact <= best + MARGIN) + 1
    return (np.array([sa[k] for k in picked], np.int64), np.array([sb[k] for k in picked],
                                                                   np.int64),
            np.array([sk[k] for k in picked], np.int64))


@numba.njit(cache=True, nogil=True)
def user_candidates(poses, body_x, body_y, nv, user):  # pragma: no cover
    """The robots FCL must measure for the smallest robot-user distance."""
    x, y = _posed(poses, body_x, body_y)
    exact = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        exact[i] = _user_distance(x[i], y[i], nv[i], user[0], user[1], user[2])
    return np.flatnonzero(exact <= exact.min() + MARGIN)
