"""The dynamical-system math shared by VPFM and its DS baselines, one function per equation.

Each function is a numba-compiled scalar function (callable from Python too, as in the tests);
`coord.controllers.ds.kernel` loops them over every (control point, neighbour) row. Vectors are passed as
their x, y components. Equation numbers refer to the VPFM paper (Tang et al.).
"""

from __future__ import annotations

import numba
import numpy as np

jit = numba.njit(cache=True, nogil=True, inline="always")


@jit
def attraction(x: float, y: float, hx: float, hy: float):
    """f(x) = -(x - x_hat), the linear attractive system (1)."""
    return hx - x, hy - y


@jit
def rigid_velocity(vx: float, vy: float, omega: float, ox: float, oy: float):
    """Velocity of a body point at offset (ox, oy) from the reference: v + omega x o (3)(15)."""
    return vx - omega * oy, vy + omega * ox


@jit
def gamma_buffer(d: float, b: float, beta: float) -> float:
    """Distance function with buffer region Gamma_k(d_k) (9)."""
    return beta * d + 1.0 if d < b else d + (beta - 1.0) * b + 1.0


@jit
def gamma_code(d: float, b: float) -> float:
    """The public code's Gamma: 1 + (d - b) beyond the buffer (its margin), 1.001 on and
    inside it (its floor); (9) with beta -> 0 outside the buffer."""
    g = d - b + 1.0
    return g if g > 1.0 else 1.001


@jit
def eigenvalues(gamma: float, c_n: float, c_e: float):
    """lambda_n = 1 - c_n / Gamma, lambda_e = 1 + c_e / Gamma (6)."""
    return 1.0 - c_n / gamma, 1.0 + c_e / gamma


@jit
def modulate(vx: float, vy: float, nx: float, ny: float, ex: float, ey: float,
             lam_n: float, lam_e: float):
    """M v with M = E D E^-1 and E = [n e] (4)(5); for a non-orthogonal basis E^-1 is the true
    inverse (with the orthonormal e = n turned by +90 deg it is E^T)."""
    det = nx * ey - ny * ex
    a = (vx * ey - vy * ex) / det  # E^-1 v: coordinate along n
    c = (nx * vy - ny * vx) / det  # ... and along e
    return lam_n * a * nx + lam_e * c * ex, lam_n * a * ny + lam_e * c * ey


@jit
def modulated_attraction(fx: float, fy: float, ux: float, uy: float, nx: float, ny: float,
                         ex: float, ey: float, lam_n: float, lam_e: float):
    """v_k,att = M_k (f - xdot_k) + xdot_k, the attraction modulated by neighbour k (2)."""
    mx, my = modulate(fx - ux, fy - uy, nx, ny, ex, ey, lam_n, lam_e)
    return mx + ux, my + uy


@jit
def dynamic_weight(gamma: float, r_sen: float) -> float:
    """w~_k = r_i,sen / (Gamma_k - 1) (8)."""
    return r_sen / (gamma - 1.0)


@jit
def repulsion_range(d_hat_ref: float, b: float, r_sen: float, beta: float) -> float:
    """gamma_k(d_hat_k,ref): repulsion range of R_k, shrinking to its buffer near its goal (11)."""
    return r_sen + 1.0 if d_hat_ref > b else beta * b + 1.0


@jit
def repulsion_strength(d_hat_ref: float, b: float, r_sen: float) -> float:
    """delta_k(d_hat_k,ref): repulsion strength regulator of R_k (12)."""
    if d_hat_ref > r_sen:
        return 1.0
    if d_hat_ref >= b:
        return d_hat_ref / r_sen
    return b / r_sen


@jit
def repulsion_speed(gamma: float, delta: float, r_sen_k: float, gamma_range: float) -> float:
    """|v_k,rep| = delta_k / (r_k,sen (Gamma_k - 1)) along n_k (10), zero unless Gamma_k < gamma_k."""
    return delta / (r_sen_k * (gamma - 1.0)) if gamma < gamma_range else 0.0


@numba.njit(cache=True, nogil=True)
def wls_system(points: np.ndarray, owner: np.ndarray, ref: np.ndarray, velocity: np.ndarray,
               weight: np.ndarray, n: int):
    """Normal equations H xi = g of the weighted least squares (W A) xi = W b (14)-(18) of
    every robot: A_j = [[1, 0, -ry], [0, 1, rx]] (16), r = x_j - x_ref, b_j the desired
    velocity of control point j, W = diag(w_j, w_j) (18); H = A^T W^2 A, g = A^T W^2 b.
    Weights are normalized per robot by their maximum (the solution is unchanged)."""
    wmax = np.zeros(n)
    for j in range(len(owner)):
        wmax[owner[j]] = max(wmax[owner[j]], weight[j])
    h = np.zeros((n, 3, 3))
    g = np.zeros((n, 3))
    for j in range(len(owner)):
        i = owner[j]
        w2 = (weight[j] / wmax[i]) ** 2
        rx, ry = points[j, 0] - ref[i, 0], points[j, 1] - ref[i, 1]
        bx, by = velocity[j, 0], velocity[j, 1]
        h[i, 0, 0] += w2
        h[i, 0, 2] -= w2 * ry
        h[i, 1, 2] += w2 * rx
        h[i, 2, 2] += w2 * (rx * rx + ry * ry)
        g[i, 0] += w2 * bx
        g[i, 1] += w2 * by
        g[i, 2] += w2 * (rx * by - ry * bx)
    for i in range(n):
        h[i, 1, 1] = h[i, 0, 0]
        h[i, 2, 0], h[i, 2, 1] = h[i, 0, 2], h[i, 1, 2]
    return h, g


_WLS_COND = 1e8  # cond(H) beyond which the normal equations lose half the digits


@numba.njit(cache=True, nogil=True)
def rigid_body_wls(points: np.ndarray, owner: np.ndarray, ref: np.ndarray, velocity: np.ndarray,
                   weight: np.ndarray, n: int) -> np.ndarray:
    """xi_i = (vx, vy, omega) of every robot: the least-squares solution of (17); the
    minimum-norm one for a robot with fewer than two control points of positive weight (its
    system is then rank-deficient). A robot with a point of zero weight (the public code's
    fusion weights) whose H is ill-conditioned (a second point of tiny weight) is solved on
    the weighted rows W A, W b themselves (SVD), not on H = A^T W^2 A."""
    h, g = wls_system(points, owner, ref, velocity, weight, n)
    weighted = np.zeros(n, np.int64)
    zero = np.zeros(n, np.bool_)
    for j in range(len(owner)):
        if weight[j] > 0.0:
            weighted[owner[j]] += 1
        else:
            zero[owner[j]] = True
    xi = np.empty((n, 3))
    for i in range(n):
        if weighted[i] < 2:
            xi[i] = np.linalg.pinv(h[i]) @ g[i]
        elif zero[i] and np.linalg.cond(h[i]) > _WLS_COND:
            xi[i] = _weighted_rows_lstsq(points, owner, ref[i], velocity, weight, i)
        else:
            xi[i] = np.linalg.solve(h[i], g[i])
    return xi


@numba.njit(cache=True, nogil=True)
def _weighted_rows_lstsq(points, owner, ref, velocity, weight, i):
    """Robot i's least squares (17) solved by SVD on its weighted rows (W A) xi = W b (16)."""
    rows = np.flatnonzero((owner == i) & (weight > 0.0))
    wmax = weight[rows].max()
    a = np.zeros((2 * len(rows), 3))
    b = np.zeros(2 * len(rows))
    for m in range(len(rows)):
        j = rows[m]
        w = weight[j] / wmax
        rx, ry = points[j, 0] - ref[0], points[j, 1] - ref[1]
        a[2 * m, 0], a[2 * m, 2], b[2 * m] = w, -w * ry, w * velocity[j, 0]
        a[2 * m + 1, 1], a[2 * m + 1, 2], b[2 * m + 1] = w, w * rx, w * velocity[j, 1]
    return np.linalg.lstsq(a, b)[0]


@jit
def gamma_plain(d: float) -> float:
    """Gamma_k(d) = d + 1: the distance function without buffer (DSM, refs. [23]-[25])."""
    return d + 1.0


@jit
def critical_gamma(d_hat_ref: float, b: float, r_sen: float, lo: float, hi: float) -> float:
    """Safe-HDSM's critical Gamma of the receiving robot (ref. [25]): `lo` within its buffer of
    its goal, `hi` beyond its sensing radius, linear in between (our reading)."""
    s = min(max((d_hat_ref - b) / max(r_sen - b, 1e-12), 0.0), 1.0)
    return lo + (hi - lo) * s


@jit
def safety_gain(gamma: float, gamma_crit: float) -> float:
    """Safe-HDSM's repulsion gain 1 / ((Gamma_crit - 1)(Gamma - 1)) inside the critical range
    (ref. [25]), zero outside."""
    return 1.0 / ((gamma_crit - 1.0) * (gamma - 1.0)) if gamma < gamma_crit else 0.0


@jit
def code_safety_range(d_hat_ref: float, r_sen: float) -> float:
    """The public code's Safe-HDSM range (a Gamma) of the receiving robot: r_sen + 1 from r_sen + 1
    metres of its goal on, shrinking linearly to 1 at 0.05 m (a threshold the code hard-codes
    there; its convergence test uses 0.03 m)."""
    g_max = r_sen + 1.0
    return 1.0 + (d_hat_ref - 0.05) * (g_max - 1.0) / g_max if d_hat_ref < g_max else g_max


@jit
def code_safety_gain(gamma: float, gamma_range: float) -> float:
    """The public code's Safe-HDSM repulsion 0.3 / ((range - 1)(Gamma - 1)) inside its range,
    zero outside (then also where the range has shrunk below 1, next to the goal)."""
    return 0.3 / ((gamma_range - 1.0) * (gamma - 1.0)) if gamma <= gamma_range else 0.0


@numba.njit(cache=True, nogil=True)
def obstacle_weights(gammas: np.ndarray) -> np.ndarray:
    """DSM's multi-obstacle weights w_k = prod_{i != k} (Gamma_i - 1) / ((Gamma_k - 1) +
    (Gamma_i - 1)) (ref. [23]): the nearest obstacle's weight tends to 1 on its surface, the
    others' to 0."""
    k_n = len(gammas)
    w = np.ones(k_n)
    for k in range(k_n):
        for i in range(k_n):
            if i != k:
                w[k] *= (gammas[i] - 1.0) / ((gammas[k] - 1.0) + (gammas[i] - 1.0))
    return w


@jit
def emergency_speed(gamma: float, gamma_e: float) -> float:
    """The public code's emergency push inside Gamma < gamma_e (its LASA library's repulsive
    obstacle): a radial speed away from R_k's reference point of 5 ((gamma_e / Gamma)^5 - gamma_e),
    Gamma taken at least 1.001 as there (0.18 m/s on the buffer for gamma_e = 1.01)."""
    return 5.0 * ((gamma_e / max(gamma, 1.001)) ** 5 - gamma_e)
