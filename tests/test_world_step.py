"""The compiled world step (`World.step`) against the numpy formulas it replaced, bit for bit:
speed limits, acceleration limits, the limits' relative change, disturbances, the Euler step
and the angle wrap."""

from __future__ import annotations

import numpy as np
import pytest

from coord.sim.geometry import regular_polygon, wrap_angle
from coord.sim.world import World, limit_acceleration, limit_speed


def _wrap(a):
    w = np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)
    return np.where(w <= -np.pi, w + 2.0 * np.pi, w)


def _step(poses, vel, cmd, v_max, omega_max, dv_max, domega_max, dt, external, hold):
    out = np.array(cmd, float)
    speed = np.hypot(out[:, 0], out[:, 1])
    out[:, :2] *= np.minimum(1.0, v_max / np.maximum(speed, 1e-300))[:, None]
    out[:, 2] = np.clip(out[:, 2], -omega_max, omega_max)
    dv = out[:, :2] - vel[:, :2]
    norm = np.hypot(dv[:, 0], dv[:, 1])
    fast = norm > dv_max
    out[fast, :2] = vel[fast, :2] + dv[fast] * (dv_max / norm[fast])[:, None]
    dw = out[:, 2] - vel[:, 2]
    spin = np.abs(dw) > domega_max
    out[spin, 2] = vel[spin, 2] + np.sign(dw[spin]) * domega_max
    excess = (np.linalg.norm(out - cmd, axis=1)
              / np.maximum(np.linalg.norm(cmd, axis=1), 1e-9))
    if external is not None:
        out = out + external
    if hold is not None:
        out = np.where(hold[:, None], 0.0, out)
    delta = dt * out
    new = poses + delta
    new[:, 2] = _wrap(new[:, 2])
    return out, new, excess, np.hypot(delta[:, 0], delta[:, 1])


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_step_is_the_numpy_formulas_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    n = 40
    for trial in range(50):
        accel = [np.inf, 10.0, 0.5][trial % 3]
        world = World(polygons=[regular_polygon(5, 0.3) for _ in range(n)],
                      poses=rng.uniform(-5, 5, (n, 3)) * [1, 1, 3], targets=np.zeros((n, 3)),
                      v_max=rng.uniform(0.2, 1.0, n), omega_max=rng.uniform(0.5, 2.0, n),
                      sensing_radius=np.ones(n), buffer=np.full(n, 0.1), accel_max=accel,
                      alpha_max=2 * accel, velocities=rng.normal(size=(n, 3)))
        cmd = rng.normal(size=(n, 3)) * rng.choice([1e-12, 0.1, 1.0, 5.0], (n, 1))
        cmd[rng.uniform(size=n) < 0.1] = 0.0
        external = rng.normal(size=(n, 3)) if trial % 4 == 1 else None
        hold = rng.uniform(size=n) < 0.3 if trial % 4 == 2 else None
        dt = [0.1, 0.05][trial % 2]
        want = _step(world.poses, world.velocities, cmd, world.v_max, world.omega_max,
                     accel * dt, 2 * accel * dt, dt, external, hold)
        moved = world.step(cmd, dt, external, hold)
        for got, ref in zip((world.velocities, world.poses, world.last_limit_excess, moved),
                            want):
            np.testing.assert_array_equal(got, ref)
        world.targets = rng.uniform(-5, 5, (n, 3)) * [1, 1, 3]
        d, a = world.target_errors()
        np.testing.assert_array_equal(d, np.hypot(*(world.poses[:, :2] - world.targets[:, :2]).T))
        np.testing.assert_array_equal(a, np.abs(_wrap(world.poses[:, 2] - world.targets[:, 2])))
        np.testing.assert_array_equal(limit_speed(cmd, world.v_max, world.omega_max),
                                      _step(np.zeros((n, 3)), cmd * 0, cmd, world.v_max,
                                            world.omega_max, np.inf, np.inf, 0.0, None,
                                            None)[0])
        prev = rng.normal(size=(n, 3))
        np.testing.assert_array_equal(limit_acceleration(cmd, prev, 0.3, 0.4), _step(
            np.zeros((n, 3)), prev, cmd, np.full(n, np.inf), np.full(n, np.inf), 0.3, 0.4,
            0.0, None, None)[0])


def test_the_compiled_wrap_is_numpys_mod():
    rng = np.random.default_rng(0)
    a = np.concatenate([rng.uniform(-20, 20, 100_000), rng.normal(size=1000) * 1e8,
                        [0.0, -0.0, np.pi, -np.pi, 2 * np.pi, -3 * np.pi,
                         np.nextafter(np.pi, 4), np.nextafter(-np.pi, -4), 1e-300]])
    got, want = wrap_angle(a), _wrap(a)
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))
    assert wrap_angle(3.5).shape == () and wrap_angle(np.zeros((2, 3))).shape == (2, 3)
