"""What a CBF-MPC robot senses each step: its obstacle slots (neighbour pieces, wall pieces,
the user) with their poses, predicted velocities, distances and closed-form distance duals.

A mixin of `cbf_mpc.controller.CBFMPC` (it reads the controller's pieces, slot owners and
config); see that module's docstring for the slot rules."""

from __future__ import annotations

import numpy as np

from coord.controllers.cbf_mpc.dual import dual_distance
from coord.sim.world import World


class Sensing:
    """Neighbour selection and distances (`_pair` cached per step, `_slots` per robot)."""

    def _pair(self, world: World, i: int, j: int, cache: dict) -> tuple:
        """Piece-pair distances (P_i, P_j) and duals of robots i, j (computed once per step)."""
        if (j, i) in cache:
            d, lam, mu = cache[j, i]  # lam on j's pieces, mu on i's: swap the roles
            pj, pi = d.shape
            return (d.T, [[mu[q][p] for q in range(pj)] for p in range(pi)],
                    [[lam[q][p] for q in range(pj)] for p in range(pi)])
        pi, pj = self.pieces[i], self.pieces[j]
        d = np.empty((len(pi), len(pj)))
        lam = [[None] * len(pj) for _ in pi]
        mu = [[None] * len(pj) for _ in pi]
        for a, qa in enumerate(pi):
            for b, qb in enumerate(pj):
                d[a, b], lam[a][b], mu[a][b] = dual_distance(qa, world.poses[i], qb, world.poses[j])
        cache[i, j] = (d, lam, mu)
        return d, lam, mu

    def _slots(self, world: World, i: int, cache: dict) -> list[tuple]:
        """Per slot: None (inactive) or (obstacle piece, its pose, its velocity, h0 (P_i,)
        distances to robot i's pieces, their duals lam[p], mu[p], owner key)."""
        out: list[tuple | None] = []
        if not self.cfg.barrier:
            return out
        r_sen = float(world.sensing_radius[i])
        near = []
        reach = r_sen + world.polygons[i].circumradius
        for j in range(world.n):
            if j == i or (np.hypot(*(world.poses[j, :2] - world.poses[i, :2]))
                          > reach + world.polygons[j].circumradius):
                continue
            d, lam, mu = self._pair(world, i, j, cache)
            if d.min() <= r_sen:
                near.append((float(d.min()), j, d, lam, mu))
        near.sort(key=lambda r: r[0])
        near = near[:self.k_slots]
        chosen = {r[1]: r for r in near}
        owner = self.slot_owner[i]
        for s, j in enumerate(owner):  # sticky: keep a slot while its robot stays chosen
            if j not in chosen:
                owner[s] = -1
        for r in near:
            if r[1] not in owner:
                owner[owner.index(-1)] = r[1]
        zero = np.zeros(3)
        for j in owner:
            for q in range(self.p_max):
                if j < 0 or q >= len(self.pieces[j]):
                    out.append(None)
                    continue
                _, _, d, lam, mu = chosen[j]
                piece = self.pieces[j][q]
                vel = world.velocities[j] if self.cfg.prediction == "constant_velocity" else zero
                out.append((piece, world.poses[j], vel, d[:, q],
                            [lam[p][q] for p in range(len(lam))],
                            [mu[p][q] for p in range(len(mu))], (j, q)))
        for w, piece in enumerate(self.walls):
            res = [dual_distance(own, world.poses[i], piece, zero) for own in self.pieces[i]]
            h0 = np.array([r[0] for r in res])
            out.append(None if h0.min() > r_sen else
                       (piece, zero, zero, h0, [r[1] for r in res], [r[2] for r in res],
                        ("wall", w)))
        if self.user_piece is not None:  # moving, non-reactive: predicted at constant velocity
            upose = np.r_[world.user.position, 0.0]
            uvel = np.r_[world.user.velocity, 0.0]
            res = [dual_distance(own, world.poses[i], self.user_piece, upose)
                   for own in self.pieces[i]]
            h0 = np.array([r[0] for r in res])
            out.append(None if h0.min() > r_sen else
                       (self.user_piece, upose, uvel, h0, [r[1] for r in res],
                        [r[2] for r in res], ("user", 0)))
        return out
