"""The DS kernel's alternatives to VPFM's weighted average (7): ref. [23]'s product of
modulations (DSM) and the public code's one neighbour velocity per control point."""

from __future__ import annotations

import numba
import numpy as np

from coord.controllers.ds.fields import eigenvalues, modulate, obstacle_weights, rigid_velocity

_CODE_NORMAL_GAIN = 1.3  # the public code's gain on a neighbour's approaching normal speed


@numba.njit(nogil=True)  # compiled into the DS kernel's stamped entry point
def code_velocity(points, point, nbr, gam, w_row, normal, poses, vel, cutoff,
                   out):  # pragma: no cover
    """The public code's neighbour velocity in (2): one per control point, the mean over the
    modulating neighbours (Gamma < cutoff) with the weights (8) of e^-(Gamma-1) (1.3 x the
    approaching normal part of R_k's linear velocity + omega_k x (x - x_k,ref)). Into out."""
    w_sum = np.zeros(len(points))
    for r in range(len(point)):
        p, k, g = point[r], nbr[r], gam[r]
        if not g < cutoff:
            continue
        nx, ny = normal[r, 0], normal[r, 1]
        s = _CODE_NORMAL_GAIN * max(vel[k, 0] * nx + vel[k, 1] * ny, 0.0)
        ox, oy = points[p, 0] - poses[k, 0], points[p, 1] - poses[k, 1]
        fade = np.exp(1.0 - max(g, 1.0))
        w = w_row[r]  # (8)
        out[p, 0] += w * fade * (s * nx - vel[k, 2] * oy)
        out[p, 1] += w * fade * (s * ny + vel[k, 2] * ox)
        w_sum[p] += w
    for p in range(len(points)):
        if w_sum[p] > 0.0:
            out[p, 0] /= w_sum[p]
            out[p, 1] /= w_sum[p]


@numba.njit(nogil=True)  # compiled into the DS kernel's stamped entry point
def product_modulation(f, points, point, nbr, gam, normal, poses, vel, c_n, c_e,
                        static_neighbors, cutoff, modulation, out,
                        n_robots):  # pragma: no cover
    """Ref. [23]'s combination: v = prod_k M_k (f - u) + u, each M_k with eigenvalues
    1 -+ w_k c / Gamma_k (6) and the weights of `obstacle_weights`; u is the weighted mean of
    the neighbours' point velocities (zero for robots with `static_neighbors`). Writes v into
    out[:, :2]."""
    n_pts = f.shape[0]
    count = np.zeros(n_pts + 1, np.int64)
    for r in range(len(point)):
        count[point[r] + 1] += 1
    start = np.cumsum(count)
    order = np.empty(len(point), np.int64)
    fill = start[:-1].copy()
    for r in range(len(point)):
        order[fill[point[r]]] = r
        fill[point[r]] += 1
    for p in range(n_pts):
        rows = order[start[p]:start[p + 1]]
        g = gam[rows]
        keep = g < cutoff
        if not modulation or not keep.any():
            out[p, 0], out[p, 1] = f[p, 0], f[p, 1]
            continue
        rows, g = rows[keep], g[keep]
        w = obstacle_weights(g)
        ux, uy = 0.0, 0.0
        for j in range(len(rows)):
            k = nbr[rows[j]]
            if not static_neighbors or k >= n_robots:  # obstacles: their velocity
                vx, vy = rigid_velocity(vel[k, 0], vel[k, 1], vel[k, 2],
                                        points[p, 0] - poses[k, 0], points[p, 1] - poses[k, 1])
                ux, uy = ux + w[j] * vx / w.sum(), uy + w[j] * vy / w.sum()
        vx, vy = f[p, 0] - ux, f[p, 1] - uy
        for j in range(len(rows) - 1, -1, -1):
            nx, ny = normal[rows[j], 0], normal[rows[j], 1]
            lam_n, lam_e = eigenvalues(g[j], c_n * w[j], c_e * w[j])  # (6)
            vx, vy = modulate(vx, vy, nx, ny, -ny, nx, lam_n, lam_e)  # (4)(5)
        out[p, 0], out[p, 1] = vx + ux, vy + uy  # (2)
