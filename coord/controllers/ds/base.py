"""The step shared by the dynamical-system controllers (VPFM, VPF, DSM, Safe-HDSM).

sense neighbours -> per control point velocity and weight (`coord.controllers.ds.kernel`, eqs. 1-14)
-> rigid-body weighted least squares (15)-(18) -> speed limits. A method is a config whose
`switches()` set the kernel; `finish` is a hook for output stages.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from coord.controllers.base import Command
from coord.controllers.ds.fields import rigid_body_wls
from coord.controllers.ds.kernel import point_velocities
from coord.controllers.ds.switches import Switches
from coord.sim.proximity import RowBuffers, sense
from coord.sim.world import World, limit_acceleration, limit_speed


@dataclass(frozen=True)
class CodeOutput:
    """The fusion and output stage of the paper's public code (GitHub
    Mikasatlx/VPFM-BioRob-EPFL), which its four methods share: its fusion weights, the velocity
    clipped to 0.6 m/s and 1.5 rad/s, the acceleration limits, then low-pass filtered 0.75 new
    + 0.25 old, converged robots stopped (the paper mentions none); off by default."""

    code_output_filter: bool = False  # code: clip to 0.6 m/s, 1.5 rad/s, then 0.75 low-pass
    accel_in_output: bool = False  # code: with the filter, the world's acceleration limits
    # applied to the clipped command before the low-pass (so a step changes by at most 0.75 of
    # them; none before the simulation sets world.dt); off: the world applies them to the
    # filtered command
    stop_when_converged: bool = False  # code: converged robots on which no repulsion acts
    # (no control point in a neighbour's repulsion range, or receiving a safety push) stopped
    stop_tolerance: float | None = None  # code: 0.03 (m and rad): "converged" for the stop;
    # None: the scenario's tolerances (the metric's)
    fusion_weights: Literal["paper", "public_code"] = "paper"  # (14); the code's: w_j = r_sen /
    # (Gamma - 1) - 1, zero from Gamma = r_sen + 1 on (all zero: uniform), far points drop out

    def output_problems(self):
        if self.stop_tolerance is not None and not self.stop_tolerance > 0:
            yield "stop_tolerance", f"must be positive, got {self.stop_tolerance}"


@dataclass(frozen=True)
class CodeModulation:
    """The public code's modulation (its LASA library), for the methods that modulate; off by
    default."""

    no_tail_effect: bool = False  # lambda_n = 1 where the point moves away from R_k
    modulation_cutoff: float | None = None  # code: 1.5, modulate only from R_k with Gamma < it
    radial_basis: bool = False  # code: E = [radial direction from x_k,ref to x, surface tangent]

    def modulation_problems(self):
        if self.modulation_cutoff is not None and not self.modulation_cutoff > 1:
            yield "modulation_cutoff", f"must exceed 1, got {self.modulation_cutoff}"

    def modulation_switches(self) -> dict:
        cutoff = np.inf if self.modulation_cutoff is None else self.modulation_cutoff
        return {"no_tail_effect": self.no_tail_effect, "modulation_cutoff": cutoff,
                    "radial_basis": self.radial_basis}


class DSController:
    """Base of the DS controllers; subclasses register themselves with their config."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.switches: Switches = cfg.switches()
        self.row_buffers = RowBuffers()  # the sensed rows' arrays, reused every step
        # `control_targets`' cache: the world and the bits of its targets it was taken for
        self._targets_of: World | None = None
        self._targets_bits = b""
        self._targets_at = np.empty((0, 2))

    def reset(self, world: World, rng: np.random.Generator) -> None:
        self.attractors = world.control_targets()
        self.start(world)
        warm = self.command(world, 0.0)  # warm-up: loads kernels, builds solvers, untimed
        self.warmup_calls = [{**c, "warmup": True} for c in warm.info.solver_calls]
        self.start(world)

    def start(self, world: World) -> None:
        """Per-episode state of an output stage (none by default)."""

    def point_velocities(self, world: World, prox) -> tuple[np.ndarray, np.ndarray]:
        """Desired velocity and fusion weight of every control point (1)-(14) (the weight in
        the public code's form with `fusion_weights = "public_code"`); records per robot in
        `self.repelled` whether a repulsion acts on one of its points (for output stages)."""
        self.attractors = self.control_targets(world)  # the targets may move (dynamic attractors)
        xdot, weight, repelled = point_velocities(world, prox, self.attractors, self.switches)
        self.repelled = np.bincount(world.control_owner, repelled, world.n) > 0
        if self.cfg.fusion_weights == "public_code":
            weight = code_fusion_weights(weight, world.control_owner, world.n)
        return xdot, weight

    def control_targets(self, world: World) -> np.ndarray:
        """`world.control_targets()`, computed again only when the world or the bits of its
        targets changed since the last call."""
        bits = world.targets.tobytes()
        if self._targets_of is not world or self._targets_bits != bits:
            self._targets_of, self._targets_bits = world, bits
            self._targets_at = world.control_targets()
        return self._targets_at

    def command(self, world: World, t: float) -> Command:
        prox = sense(world, self.row_buffers)
        xdot, weight = self.point_velocities(world, prox)  # (1)-(14)
        xi = rigid_body_wls(prox.points, world.control_owner, world.poses[:, :2],
                            xdot, weight, world.n)  # (15)-(18)
        return Command(self.finish(world, limit_speed(xi, world.v_max, world.omega_max)))

    def finish(self, world: World, xi: np.ndarray) -> np.ndarray:
        """The public code's output stage (`CodeOutput`), when asked for; identity by default.
        Its low-pass filter blends with the robots' current velocities, as the code does."""
        cfg = self.cfg
        if cfg.code_output_filter:
            xi = limit_speed(xi, np.full(world.n, 0.6), np.full(world.n, 1.5))
            if cfg.accel_in_output and world.dt is not None:  # no period: no limits
                xi = limit_acceleration(xi, world.velocities, world.accel_max * world.dt,
                                        world.alpha_max * world.dt)
            xi = 0.75 * xi + 0.25 * world.velocities
        if cfg.stop_when_converged:  # as the code: only while no repulsion acts on it
            if cfg.stop_tolerance is None:
                converged = world.converged()
            else:
                d, a = world.target_errors()
                converged = (d <= cfg.stop_tolerance) & (a <= cfg.stop_tolerance)
            xi = np.where((converged & ~self.repelled)[:, None], 0.0, xi)
        return xi


def code_fusion_weights(weight: np.ndarray, owner: np.ndarray, n: int) -> np.ndarray:
    """The public code's fusion weights from (14)'s w = r_sen / (Gamma - 1): w - 1 where
    positive (Gamma < r_sen + 1), else 0; a robot whose weights are all zero weighs its points
    alike."""
    out = np.maximum(weight - 1.0, 0.0)
    none = np.bincount(owner, out > 0.0, n) == 0
    out[none[owner]] = 1.0
    return out
