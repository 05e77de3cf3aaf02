"""The compiled kernels of VPFM-QP's assembly give what the plain numpy formulas give, bit for
bit, on random cases: the barrier rows (`barrier._rows`), the robots block's normals and
neighbour point velocities (`robots._normals`), pruning (`assembly.prune`) and the padded
stacking of the blocks' rows (`assembly.assemble`)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from coord.controllers.qp.assembly import assemble, prune
from coord.controllers.qp.constraints import Barrier, Context, Fixed
from coord.controllers.qp.constraints.barrier import BarrierConfig, barrier_rows
from coord.controllers.qp.constraints.robots import _normals

LAYOUT = {"vx": 0, "vy": 1, "omega": 2, "s": 3, "s_lane": 4}


def _bits(x: np.ndarray) -> bytes:
    return np.ascontiguousarray(x, dtype=float).tobytes()  # -0.0 and 0.0 differ


def _signed(rng, shape, zeros=0.2):
    """Normal values with some +0.0 and -0.0 entries (their sign must come out as numpy's)."""
    x = rng.normal(size=shape)
    x[rng.random(shape) < zeros / 2] = 0.0
    x[rng.random(shape) < zeros / 2] = -0.0
    return x


def _reference_rows(cfg, poses, dt, i, d, n, p_i, v_k, slack, reciprocal, n_vars):
    """The barrier rows as plain numpy (the formulas of `barrier`'s module docstring)."""
    r = p_i - poses[i, :2]
    decay = cfg.alpha * (d - cfg.d_safe) / dt
    lower = -0.5 * decay if reciprocal else np.einsum("ij,ij->i", n, v_k) - decay
    a = np.zeros((len(d), n_vars))
    a[:, LAYOUT["vx"]], a[:, LAYOUT["vy"]] = n[:, 0], n[:, 1]
    a[:, LAYOUT["omega"]] = n[:, 1] * r[:, 0] - n[:, 0] * r[:, 1]
    a[:, LAYOUT[slack]] = 1.0
    return a, lower


@pytest.mark.parametrize("reciprocal", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_barrier_rows_equal_the_numpy_formulas(seed, reciprocal):
    rng = np.random.default_rng(seed)
    n_robots, m = 7, 60
    i = np.sort(rng.integers(0, n_robots, m))
    d = np.abs(rng.normal(size=m)) * 0.3
    d[:5] = 0.02  # d = d_safe: a zero decay
    n, p_i, v_k = _signed(rng, (m, 2)), rng.normal(size=(m, 2)), _signed(rng, (m, 2), 0.6)
    poses = rng.normal(size=(n_robots, 3))
    world = types.SimpleNamespace(n=n_robots, dt=0.05, poses=poses)
    cfg = BarrierConfig(alpha=0.3, d_safe=0.02, max_rows=m)
    ctx = Context(world, None, LAYOUT, 5, True)
    got = barrier_rows(cfg, ctx, i, d, n, p_i, v_k, "s_lane", reciprocal, selected=True)
    a, lower = _reference_rows(cfg, poses, 0.05, i, d, n, p_i, v_k, "s_lane", reciprocal, 5)
    assert _bits(got.a) == _bits(a) and _bits(got.lo) == _bits(lower)
    assert np.array_equal(got.owner, i)


@pytest.mark.parametrize("seed", range(4))
def test_normals_and_neighbour_velocities_equal_the_numpy_formulas(seed):
    rng = np.random.default_rng(seed)
    m, n_robots = 50, 6
    p_i, p_k = rng.normal(size=(m, 2)), rng.normal(size=(m, 2))
    d = np.hypot(*(p_i - p_k).T)
    d[:3] = 0.0  # touching: the 1e-12 floor
    k = rng.integers(0, n_robots, m)
    vel, poses = _signed(rng, (n_robots, 3), 0.5), rng.normal(size=(n_robots, 3))
    n, v = _normals(p_i, p_k, d, k, vel, poses)
    v_k, p_ref = vel[k], poses[k, :2]
    want_n = (p_i - p_k) / np.maximum(d, 1e-12)[:, None]
    want_v = v_k[:, :2] + v_k[:, 2:3] * np.stack([-(p_k - p_ref)[:, 1], (p_k - p_ref)[:, 0]], 1)
    assert _bits(n) == _bits(want_n) and _bits(v) == _bits(want_v)


def _random_barrier(rng, n_robots, m, n_vars=4):
    owner = np.sort(rng.integers(0, n_robots, m))
    return Barrier(_signed(rng, (m, n_vars)), rng.normal(size=m) * 2, owner)


@pytest.mark.parametrize("seed", range(4))
def test_prune_keeps_the_rows_the_numpy_test_keeps(seed):
    rng = np.random.default_rng(seed)
    rows = _random_barrier(rng, 9, 80)
    v_box, w_box = rng.uniform(0.1, 1.5, 9), rng.uniform(0.1, 3.0, 9)
    o = rows.owner
    worst = -(v_box[o] * np.hypot(rows.a[:, 0], rows.a[:, 1]) + w_box[o] * np.abs(rows.a[:, 2]))
    rows.lo[:10] = worst[:10]  # on the boundary: left out
    keep = rows.lo > worst
    got = prune(rows, LAYOUT, v_box, w_box)
    assert 0 < keep.sum() < len(keep)
    assert _bits(got.a) == _bits(rows.a[keep]) and _bits(got.lo) == _bits(rows.lo[keep])
    assert np.array_equal(got.owner, o[keep])


def _reference_pad(rows: Barrier, n: int, n_vars: int):
    """Each robot's rows in slots 0, 1, ... of (n, k, n_vars), the rest 0 >= -1."""
    bounds = np.searchsorted(rows.owner, np.arange(n + 1))
    k = int(np.diff(bounds).max(initial=0))
    a, lo = np.zeros((n, k, n_vars)), np.full((n, k), -1.0)
    slot = np.arange(len(rows.owner)) - bounds[rows.owner]
    a[rows.owner, slot], lo[rows.owner, slot] = rows.a, rows.lo
    return a, lo, np.full((n, k), np.inf)


class _Stub:
    """A block that returns fixed rows."""

    def __init__(self, out, slack=None):
        self.out, self.slack = out, slack

    def rows(self, ctx):
        return self.out


@pytest.mark.parametrize("seed", range(4))
def test_assemble_stacks_padded_barriers_slacks_and_fixed_rows_as_concatenation(seed):
    rng = np.random.default_rng(seed)
    n, nv = 8, 5
    barriers = [_random_barrier(rng, n, 30, nv), _random_barrier(rng, n, 0, nv),
                _random_barrier(rng, n, 11, nv)]
    fixed = Fixed(rng.normal(size=(n, 3, nv)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
    blocks = [_Stub(barriers[0], "s"), _Stub(fixed), _Stub(barriers[1], "s"),
              _Stub(barriers[2], "s_lane")]
    ctx = Context(types.SimpleNamespace(n=n), None, LAYOUT, nv, True)
    a, lo, hi, _ = assemble(blocks, ctx, prune_rows=False)
    parts = [_reference_pad(b, n, nv) for b in barriers]
    for name in ("s", "s_lane"):
        parts.append((np.broadcast_to(np.eye(nv)[LAYOUT[name]], (n, 1, nv)), np.zeros((n, 1)),
                      np.full((n, 1), np.inf)))
    parts.append((fixed.a, fixed.lo, fixed.hi))
    for got, want in zip((a, lo, hi), (np.concatenate([p[j] for p in parts], 1)
                                       for j in range(3))):
        assert _bits(got) == _bits(want)
