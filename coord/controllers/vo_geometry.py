"""The velocity obstacle of two convex polygons, and the grid search over candidate velocities:
the compiled kernels of Polytopic VO (`coord.controllers.polytopic_vo`).

MD = B (+) (-A) is the hull of the vertex-pair directions b - a, inflated by the margin m; its
cone is bounded by the extreme angles of those directions (widened by asin(m / |b - a|)),
taken about MD's centroid direction so the +-pi cut never splits a cone. Truncated by the
horizon H: w is in the VO iff the ray w t, 0 <= t <= H, meets MD (+) disc(m). A pair within
the margin (cone > pi) blocks the approaching w (w . q > 0, q MD's nearest point).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import shapely

_KMAX = 200  # the candidate grid's cap: K steps each way, (2 K + 1)^2 candidates


def convex_hull(v: np.ndarray) -> np.ndarray:
    """Convex hull vertices (CCW, not closed) of points v (K, 2)."""
    h = shapely.geometry.polygon.orient(shapely.MultiPoint(np.asarray(v, float)).convex_hull)
    return np.ascontiguousarray(np.asarray(h.exterior.coords)[:-1])


@numba.njit(cache=True)
def _msum(p, q):  # pragma: no cover
    """Minkowski sum of convex CCW polygons p, q: the hull of all p_i + q_j, by merging edges."""
    i0 = j0 = 0
    for i in range(1, len(p)):  # start both at their lowest (then leftmost) vertex
        i0 = i if (p[i, 1], p[i, 0]) < (p[i0, 1], p[i0, 0]) else i0
    for j in range(1, len(q)):
        j0 = j if (q[j, 1], q[j, 0]) < (q[j0, 1], q[j0, 0]) else j0
    h, n, i, j, a, b = np.empty((len(p) + len(q), 2)), 0, 0, 0, len(p), len(q)
    while i < a or j < b:
        pi, pn, qj, qn = (i0 + i) % a, (i0 + i + 1) % a, (j0 + j) % b, (j0 + j + 1) % b
        h[n, 0], h[n, 1] = p[pi, 0] + q[qj, 0], p[pi, 1] + q[qj, 1]
        n += 1
        c = ((p[pn, 0] - p[pi, 0]) * (q[qn, 1] - q[qj, 1])
             - (p[pn, 1] - p[pi, 1]) * (q[qn, 0] - q[qj, 0]))
        i, j = i + ((c >= 0 and i < a) or j >= b), j + ((c <= 0 and j < b) or i >= a)
    return h[:n]


@numba.njit(cache=True)
def _prep(va, vb, m, E, R):  # pragma: no cover
    """Pair of convex CCW va, vb: MD's edges into E rows (x0, y0, ex, ey, L, nx, ny, n.x0 + m',
    |x0|^2 - m'^2); into R[:11] (edges, state, qx, qy, left leg, right leg, m', nearest and farthest
    distance of MD (+) disc(m')). State 0: apart; 1: within m (m' = 0: t_c = time to touch); 2:
    overlapping."""
    h = _msum(vb, -va)
    n = len(h)
    gx, gy = vb[:, 0].mean() - va[:, 0].mean(), vb[:, 1].mean() - va[:, 1].mean()
    inside, best, qx, qy, bx, by = True, np.inf, gx, gy, 0.0, 0.0
    for e in range(n):
        x0, y0, x1, y1 = h[e, 0], h[e, 1], h[(e + 1) % n, 0], h[(e + 1) % n, 1]
        L = max(math.hypot(x1 - x0, y1 - y0), 1e-300)
        ex, ey = (x1 - x0) / L, (y1 - y0) / L
        E[e, 0], E[e, 1], E[e, 2], E[e, 3], E[e, 4], E[e, 5], E[e, 6] = x0, y0, ex, ey, L, ey, -ex
        inside = inside and ey * x0 - ex * y0 >= 0
        s = min(max(-(x0 * ex + y0 * ey), 0.0), L)
        cx, cy = x0 + s * ex, y0 + s * ey
        if cx * cx + cy * cy < best:
            best, bx, by = cx * cx + cy * cy, cx, cy
    state = 2 if inside else (1 if math.sqrt(best) < m else 0)
    ref, lo, hi = math.atan2(gy, gx), np.inf, -np.inf
    if state == 0:
        for e in range(n):
            rel = math.atan2(h[e, 1], h[e, 0]) - ref
            rel = rel - 2 * np.pi * math.floor((rel + np.pi) / (2 * np.pi))
            wid = math.asin(min(1.0, m / math.hypot(h[e, 0], h[e, 1])))
            lo, hi = min(lo, rel - wid), max(hi, rel + wid)
        if hi - lo >= np.pi:  # numerically on the margin: treat as within it
            state = 1
    if state != 0:
        qx, qy, lo, hi = (bx, by, 0.0, 0.0) if state == 1 else (qx, qy, 0.0, 0.0)
    mm = m if state == 0 else 0.0
    for e in range(n):
        E[e, 7] = E[e, 5] * E[e, 0] + E[e, 6] * E[e, 1] + mm
        E[e, 8] = E[e, 0] ** 2 + E[e, 1] ** 2 - mm * mm
    R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7], R[8], R[9], R[10] = (
        n, state, qx, qy, math.cos(ref + hi), math.sin(ref + hi), math.cos(ref + lo),
        math.sin(ref + lo), mm, math.sqrt(best) - mm, np.sqrt((h ** 2).sum(1)).max() + mm)


@numba.njit(cache=True)
def _entry(E, j, n, mm, wx, wy):  # pragma: no cover
    """Earliest t >= 0 at which w t enters MD_j (+) disc(mm) (inf: never); origin outside it."""
    best, a = np.inf, wx * wx + wy * wy
    if a == 0.0:
        return best
    for e in range(n):
        x0, y0, c = E[j, e, 0], E[j, e, 1], E[j, e, 7]
        dn = E[j, e, 5] * wx + E[j, e, 6] * wy
        if c < 0.0 and dn < 0.0:  # the offset edge faces the origin
            t = c / dn
            s = E[j, e, 2] * (wx * t - x0) + E[j, e, 3] * (wy * t - y0)
            if 0.0 <= s <= E[j, e, 4] and t < best:
                best = t
        if mm > 0.0:  # the disc about the vertex
            b = wx * x0 + wy * y0
            disc = b * b - a * E[j, e, 8]
            if b > 0.0 and disc >= 0.0:
                best = min(best, (b - math.sqrt(disc)) / a)
    return best


@numba.njit(cache=True)
def _time(E, P, j, wx, wy, H):  # pragma: no cover
    """(t_c, in the VO) of relative velocity w against prepared pair j. With a finite horizon
    H, t_c is exact only where needed to decide membership (distance bounds decide the rest)."""
    n, state = int(P[j, 0]), int(P[j, 1])
    if state == 0:
        if P[j, 6] * wy - P[j, 7] * wx < 0.0 or wx * P[j, 5] - wy * P[j, 4] < 0.0:
            return np.inf, False  # outside the cone
        reach2 = (wx * wx + wy * wy) * H * H  # not near MD by H; or in the cone and beyond it
        if H < np.inf and (reach2 < P[j, 9] ** 2 or reach2 >= P[j, 10] ** 2):
            return (np.inf, False) if reach2 < P[j, 9] ** 2 else (0.0, True)
        t = _entry(E, j, n, P[j, 8], wx, wy)
        return t, t <= H
    if wx * P[j, 2] + wy * P[j, 3] <= 1e-12:  # within the margin and not approaching
        return np.inf, False
    return (0.0 if state == 2 or H < np.inf else _entry(E, j, n, 0.0, wx, wy)), True


@numba.njit(cache=True)
def _apex(P, vi, vk, mode, static_vo):  # pragma: no cover
    """(px, py, s) of one pair: w = s (v - p); a neighbour at rest gets the VO apex if asked."""
    if mode == 0 or (static_vo and vk[0] == 0.0 and vk[1] == 0.0):
        return vk[0], vk[1], 1.0
    px, py = 0.5 * (vi[0] + vk[0]), 0.5 * (vi[1] + vk[1])
    if mode == 1 or P[1] != 0:
        return px, py, 2.0 if mode == 1 else 1.0
    # HRVO: keep the RVO leg on the side of v_A, the VO leg on the other (Snape et al. 2011)
    right = (P[4] + P[6]) * (vi[1] - py) - (P[5] + P[7]) * (vi[0] - px) <= 0.0
    d1x, d1y, d2x, d2y = (P[6], P[7], P[4], P[5]) if right else (P[4], P[5], P[6], P[7])
    den = d1x * d2y - d1y * d2x
    a = ((vk[0] - px) * d2y - (vk[1] - py) * d2x) / den if abs(den) > 1e-9 else 0.0
    return px + a * d1x, py + a * d1y, 1.0


@numba.njit(cache=True)
def plan_velocities(verts, nv, vel, vdes, vmax, start, nbr, margin, mode, static_vo, horizon,
                    box, step, weight, out, penal):  # pragma: no cover
    """Each robot's velocity into out (N, 2): of a `step` grid of the box |v - v_A|_inf <= box plus
    v_des clipped to it, within v_max, the free one nearest v_des (exact ties: right of v_des),
    else (penal[i]) the one minimizing weight / t_c + |v - v_des|."""
    hm = 2 * verts.shape[1]
    for i in range(len(start) - 1):  # robots; bodies past them are obstacles
        nn = start[i + 1] - start[i]
        E, P = np.empty((nn, hm, 9)), np.empty((nn, 14))
        for j in range(nn):
            k = nbr[start[i] + j]
            _prep(verts[i, :nv[i]], verts[k, :nv[k]], margin[start[i] + j], E[j], P[j])
            P[j, 11], P[j, 12], P[j, 13] = _apex(P[j], vel[i], vel[k],
                                                 mode if k < len(start) - 1 else 0, static_vo)
        K = min(int(box / step + 1e-9), _KMAX)
        cand = np.empty(((2 * K + 1) ** 2 + 1, 2))
        cand[0] = np.minimum(np.maximum(vdes[i], vel[i] - box), vel[i] + box)
        for a in range((2 * K + 1) ** 2):  # the grid about the current velocity
            cand[1 + a, 0] = vel[i, 0] + (a // (2 * K + 1) - K) * step
            cand[1 + a, 1] = vel[i, 1] + (a % (2 * K + 1) - K) * step
        dx, dy = cand[:, 0] - vdes[i, 0], cand[:, 1] - vdes[i, 1]  # exact ties: right of v_des
        cost = np.hypot(dx, dy) + 1e-9 * (vdes[i, 0] * dy - vdes[i, 1] * dx)
        cost[np.hypot(cand[:, 0], cand[:, 1]) > vmax[i] * (1 + 1e-9)] = np.inf
        order = np.full(len(cost), np.argmin(cost))  # the best one; all sorted if it is taken
        first, found, best, bc = 0, False, np.inf, order[0]  # first: the last blocker
        for rnd in range(2):  # 0: nearest free candidate; 1: least penalty
            lim = horizon if rnd == 0 else np.inf
            for p in range(len(cost)):
                if p == 1 and rnd == 0:
                    order = np.argsort(cost, kind="mergesort")
                c = order[p]
                if cost[c] == np.inf or cost[c] >= best:
                    break  # sorted by cost, and the penalty is at least the cost
                free, tmin = True, np.inf
                for jj in range(nn):
                    j = (jj + first) % nn
                    t, blk = _time(E, P, j, P[j, 13] * (cand[c, 0] - P[j, 11]),
                                   P[j, 13] * (cand[c, 1] - P[j, 12]), lim)
                    tmin = min(tmin, t)
                    if rnd == 0 and blk:
                        free, first = False, j
                        break
                    if rnd == 1 and weight / max(tmin, 1e-300) + cost[c] >= best:
                        break
                if rnd == 0 and free:
                    found, bc = True, c
                    break
                if rnd == 1 and weight / max(tmin, 1e-300) + cost[c] < best:
                    best, bc = weight / max(tmin, 1e-300) + cost[c], c
            if found:
                break
        out[i, 0], out[i, 1], penal[i] = cand[bc, 0], cand[bc, 1], not found


@numba.njit(cache=True)
def _pair_many(V, nv, m, W, H, E, P, inside, times):  # pragma: no cover
    j = len(E) - 1  # the one pair (a run-time index, as in plan_velocities)
    _prep(V[0, :nv[0]], V[1, :nv[1]], m, E[j], P[j])
    for r in range(len(W)):
        inside[r] = _time(E, P, j, W[r, 0], W[r, 1], H)[1]
        times[r] = _time(E, P, j, W[r, 0], W[r, 1], np.inf)[0]


def pair_vo(va: np.ndarray, vb: np.ndarray, w: np.ndarray, horizon: float,
            margin: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float] | None]:
    """Polygon A (world vertices va) at relative velocity w (K, 2) w.r.t. B (vb): (K,) in the VO;
    (K,) earliest time within `margin` of B (inf: never; already within it: 0 if overlapping, else
    the time to touch, for approaching w); the cone (right leg angle, width), None within m."""
    va, vb = convex_hull(va), convex_hull(vb)
    V = np.zeros((2, max(len(va), len(vb)), 2))
    V[0, :len(va)], V[1, :len(vb)] = va, vb
    w = np.ascontiguousarray(w, dtype=float).reshape(-1, 2)
    E, P = np.empty((1, 2 * V.shape[1], 9)), np.empty((1, 14))
    inside, times = np.empty(len(w), np.bool_), np.empty(len(w))
    _pair_many(V, np.array([len(va), len(vb)]), float(margin), w, float(horizon), E, P, inside,
               times)
    right, left = math.atan2(P[0, 7], P[0, 6]), math.atan2(P[0, 5], P[0, 4])
    return inside, times, (right, (left - right) % (2 * np.pi)) if P[0, 1] == 0 else None
