"""Dual distance between posed convex polygons, for the duality-based CBF-MPC (`cbf_mpc`).

A convex piece is {y : A y <= b} in its own body frame, A with unit outward rows (one per
edge). Posed by (R, t) it is {z : A R^T z <= b + A R^T t} in the world. The Euclidean
distance between two posed pieces P = {A_w z <= b_w} and O = {G_w z <= g_w} is the optimum of
the dual program (Thirugnanam et al., ICRA 2022, arXiv 2109.12313)

    max  -b_w^T lam - g_w^T mu
    s.t.  A_w^T lam + G_w^T mu = 0,   ||A_w^T lam||_2 <= 1,   lam, mu >= 0,

and any feasible (lam, mu) gives a lower bound on the distance (weak duality); for
overlapping pieces the optimum is 0 (lam = mu = 0). `dual_distance` solves it in closed form
(a numba kernel, ~5 us): separating-axis test, nearest points over vertex-edge pairs, then
lam (mu) the non-negative combination of the faces active at the nearest point of P (O) that
equals the unit direction n from P's nearest point to O's (-n for mu). The controller uses it
for the current distance h0 and to initialise the NLP's dual variables; `barrier_rows` gives
the same program's rows symbolically for the NLP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from coord.sim.geometry import rotation


@dataclass(frozen=True, eq=False)
class Piece:
    """A convex polygon: CCW vertices (M, 2) and half-spaces A (M, 2) unit rows, b (M,)."""

    vertices: np.ndarray
    A: np.ndarray
    b: np.ndarray

    @classmethod
    def from_vertices(cls, vertices: np.ndarray) -> Piece:
        v = np.asarray(vertices, float)
        e = np.roll(v, -1, axis=0) - v
        n = np.stack([e[:, 1], -e[:, 0]], axis=1)  # edge turned clockwise: outward for CCW
        n /= np.hypot(n[:, 0], n[:, 1])[:, None]
        return cls(v, n, np.einsum("ij,ij->i", n, v))

    @property
    def m(self) -> int:
        return len(self.b)


def posed(piece: Piece, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World vertices, A_w = A R^T and b_w = b + A R^T t of a piece at pose (x, y, phi)."""
    r = rotation(float(pose[2]))
    t = np.asarray(pose[:2], float)
    a_w = piece.A @ r.T
    return piece.vertices @ r.T + t, a_w, piece.b + a_w @ t


def dual_distance(p: Piece, pose_p: np.ndarray, o: Piece, pose_o: np.ndarray
                  ) -> tuple[float, np.ndarray, np.ndarray]:
    """(distance, lam (M_p,), mu (M_o,)) of piece p at pose_p and piece o at pose_o.

    Separated pieces: the Euclidean distance and an optimal dual pair (lam on p's rows, mu on
    o's rows, so -b_w^T lam - g_w^T mu equals the distance). Touching or overlapping: 0 and a
    feasible dual pair along the separating-axis face of least penetration, whose dual value is
    that (non-positive) separation: an initial guess with a useful gradient, where the
    optimal duals (0, 0) would have none.
    """
    lam, mu = np.zeros(p.m), np.zeros(o.m)
    d = _dual_distance(p.vertices, p.A, p.b, np.asarray(pose_p, np.float64), o.vertices, o.A,
                       o.b, np.asarray(pose_o, np.float64), lam, mu)
    return d, lam, mu


@numba.njit(cache=True, nogil=True)
def _pose(v, a, b, pose):  # pragma: no cover
    """World vertices, rows A R^T and offsets b + A R^T t."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    m = v.shape[0]
    vw, aw, bw = np.empty((m, 2)), np.empty((m, 2)), np.empty(m)
    for f in range(m):
        vw[f, 0] = c * v[f, 0] - s * v[f, 1] + pose[0]
        vw[f, 1] = s * v[f, 0] + c * v[f, 1] + pose[1]
        aw[f, 0] = c * a[f, 0] - s * a[f, 1]
        aw[f, 1] = s * a[f, 0] + c * a[f, 1]
        bw[f] = b[f] + aw[f, 0] * pose[0] + aw[f, 1] * pose[1]
    return vw, aw, bw


@numba.njit(cache=True, nogil=True)
def _separation(aw, bw, vo):  # pragma: no cover
    """Largest over faces of (aw, bw) of the smallest slack of the other polygon's vertices:
    (separation, that face, the vertex attaining it)."""
    best, bf, bk = -np.inf, 0, 0
    for f in range(aw.shape[0]):
        lo, lk = np.inf, 0
        for k in range(vo.shape[0]):
            sl = aw[f, 0] * vo[k, 0] + aw[f, 1] * vo[k, 1] - bw[f]
            if sl < lo:
                lo, lk = sl, k
        if lo > best:
            best, bf, bk = lo, f, lk
    return best, bf, bk


@numba.njit(cache=True, nogil=True)
def _nearest(pts, verts):  # pragma: no cover
    """(squared distance, point index, nearest x, nearest y) over points x edges of verts."""
    best, bi, bx, by = np.inf, 0, 0.0, 0.0
    m = verts.shape[0]
    for e in range(m):
        ax, ay = verts[e, 0], verts[e, 1]
        ux, uy = verts[(e + 1) % m, 0] - ax, verts[(e + 1) % m, 1] - ay
        den = ux * ux + uy * uy
        for i in range(pts.shape[0]):
            s = min(max(((pts[i, 0] - ax) * ux + (pts[i, 1] - ay) * uy) / den, 0.0), 1.0)
            qx, qy = ax + s * ux, ay + s * uy
            d2 = (pts[i, 0] - qx) ** 2 + (pts[i, 1] - qy) ** 2
            if d2 < best:
                best, bi, bx, by = d2, i, qx, qy
    return best, bi, bx, by


@numba.njit(cache=True, nogil=True)
def _weights(aw, bw, px, py, nx, ny, tol, out):  # pragma: no cover
    """out >= 0 on at most two faces active at (px, py) with aw^T out = (nx, ny): the best
    non-negative fit over single faces and pairs of active faces."""
    m = aw.shape[0]
    slack = aw[:, 0] * px + aw[:, 1] * py - bw
    active = np.flatnonzero(slack >= -tol)
    if active.size == 0:
        active = np.array([np.argmax(slack)])
    best, f1, f2, w1, w2 = np.inf, -1, -1, 0.0, 0.0
    for ia in range(active.size):
        f = active[ia]
        w = max(aw[f, 0] * nx + aw[f, 1] * ny, 0.0)  # unit rows: the projection
        r = (w * aw[f, 0] - nx) ** 2 + (w * aw[f, 1] - ny) ** 2
        if r < best:
            best, f1, f2, w1, w2 = r, f, -1, w, 0.0
        for ib in range(ia + 1, active.size):
            g = active[ib]
            det = aw[f, 0] * aw[g, 1] - aw[g, 0] * aw[f, 1]
            if abs(det) < 1e-12:
                continue
            u = (nx * aw[g, 1] - ny * aw[g, 0]) / det  # Cramer: u a_f + v a_g = n
            v = (aw[f, 0] * ny - aw[f, 1] * nx) / det
            if u < 0.0 or v < 0.0:
                continue
            r = (u * aw[f, 0] + v * aw[g, 0] - nx) ** 2 + (u * aw[f, 1] + v * aw[g, 1] - ny) ** 2
            if r < best:
                best, f1, f2, w1, w2 = r, f, g, u, v
    for f in range(m):
        out[f] = 0.0
    out[f1] = w1
    if f2 >= 0:
        out[f2] = w2


@numba.njit(cache=True, nogil=True)
def _dual_distance(v1, a1, b1, pose1, v2, a2, b2, pose2, lam, mu):  # pragma: no cover
    vp, aw, bw = _pose(v1, a1, b1, pose1)
    vo, gw, hw = _pose(v2, a2, b2, pose2)
    sep_p, fp, kp = _separation(aw, bw, vo)
    sep_o, fo, ko = _separation(gw, hw, vp)
    if max(sep_p, sep_o) <= 0.0:  # overlap: duals along the axis of least penetration
        tol = 1e-9 * (1.0 + max(np.abs(vp).max(), np.abs(vo).max()))
        if sep_p >= sep_o:  # p's face fp; o's vertex kp deepest along it
            lam[:] = 0.0
            lam[fp] = 1.0
            _weights(gw, hw, vo[kp, 0], vo[kp, 1], -aw[fp, 0], -aw[fp, 1], tol, mu)
        else:
            mu[:] = 0.0
            mu[fo] = 1.0
            _weights(aw, bw, vp[ko, 0], vp[ko, 1], -gw[fo, 0], -gw[fo, 1], tol, lam)
        return 0.0
    d2a, ia, zx, zy = _nearest(vp, vo)  # p's vertices to o's edges
    d2b, ib, yx, yy = _nearest(vo, vp)  # o's vertices to p's edges
    if d2a <= d2b:
        yx, yy = vp[ia, 0], vp[ia, 1]
    else:
        zx, zy = vo[ib, 0], vo[ib, 1]
    d = np.sqrt((zx - yx) ** 2 + (zy - yy) ** 2)
    nx, ny = (zx - yx) / d, (zy - yy) / d
    tol = 1e-9 * (1.0 + max(np.abs(vp).max(), np.abs(vo).max()))
    _weights(aw, bw, yx, yy, nx, ny, tol, lam)
    _weights(gw, hw, zx, zy, -nx, -ny, tol, mu)
    return d


def dual_value(p: Piece, pose_p: np.ndarray, o: Piece, pose_o: np.ndarray, lam: np.ndarray,
               mu: np.ndarray) -> tuple[float, float, float]:
    """Dual objective -b_w^T lam - g_w^T mu, equality residual ||A_w^T lam + G_w^T mu|| and
    ||A^T lam|| of a dual pair (for checks)."""
    _, a_w, b_w = posed(p, pose_p)
    _, g_w, h_w = posed(o, pose_o)
    return (float(-b_w @ lam - h_w @ mu), float(np.linalg.norm(a_w.T @ lam + g_w.T @ mu)),
            float(np.linalg.norm(p.A.T @ lam)))


def barrier_rows(ca, lam, mu, a: np.ndarray, b: np.ndarray, g_mat, g_vec, robot, obstacle):
    """Symbolic (casadi) rows of the dual constraints of one robot piece {A y <= b} (numbers)
    posed at robot = (x, y, phi) and one obstacle piece {G y <= g} (G (M, 2), g (M,)
    symbols) posed at obstacle = (x, y, phi), both expressions, in the obstacle's frame:

        hd  = -b^T lam - g^T mu - delta^T R(theta) A^T lam   (the dual distance; <= distance)
        eq  =  R(theta) A^T lam + G^T mu                     (= 0, two rows)
        nrm =  ||A^T lam||^2                                 (<= 1)

    with theta = phi - phi_o and delta = R(phi_o)^T (t - t_o), the robot's pose relative to
    the obstacle. hd is -b_w^T lam - g_w^T mu of eq. (8), since b_w = b + A R(theta)^T delta
    there. Returns (hd, eq (2,), nrm)."""
    ath = ca.mtimes(ca.DM(a.T), lam)  # A^T lam, (2,)
    co, so = ca.cos(obstacle[2]), ca.sin(obstacle[2])
    dx, dy = robot[0] - obstacle[0], robot[1] - obstacle[1]
    delta = ca.vertcat(co * dx + so * dy, -so * dx + co * dy)
    th = robot[2] - obstacle[2]
    ct, st = ca.cos(th), ca.sin(th)
    ra = ca.vertcat(ct * ath[0] - st * ath[1], st * ath[0] + ct * ath[1])
    hd = -ca.dot(ca.DM(b), lam) - ca.dot(g_vec, mu) - ca.dot(delta, ra)
    return hd, ra + ca.mtimes(g_mat.T, mu), ca.dot(ath, ath)
