"""A controller plugin: every robot heads straight for its target, ignoring the others.

Registered through coord's public API, from outside the package; an experiment file names it
(`plugins = ["straight"]`, see `straight.toml` beside this file) and every executor's workers
import it before their first episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import coord


@dataclass(frozen=True)
class StraightConfig:
    gain: float = 1.0  # proportional gain on the pose error [1/s]

    def check(self):
        if not self.gain > 0:
            yield "gain", f"must be positive, got {self.gain}"


@coord.register_controller("straight", StraightConfig)
class Straight:
    """Velocity = gain * (target - pose), angle wrapped; the world clips it to v_max."""

    def __init__(self, cfg: StraightConfig) -> None:
        self.cfg = cfg

    def reset(self, world, rng: np.random.Generator) -> None:
        pass

    def command(self, world, t: float) -> coord.Command:
        error = world.targets - world.poses
        error[:, 2] = (error[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return coord.Command(self.cfg.gain * error)
