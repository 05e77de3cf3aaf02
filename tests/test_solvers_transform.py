"""`solvers.transform`: a change of variables x = T x' leaves solutions, duals and statuses."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import (
    QP,
    SOC,
    SolverInputError,
    Status,
    diagonal,
    make_solver,
    restore_solution,
    transform_arrays,
    transform_qp,
    whitening,
)
from solvers.bench import controller_qp


def random_qp(rng: np.random.Generator, n: int = 4, cone: bool = False,
              big: float = 1000.0) -> QP:
    """Two-sided, one-sided and equality rows around a feasible point, an ill-conditioned P
    and a large linear cost ``big`` on the last variable (as the controller's penalty)."""
    x0 = rng.uniform(-0.3, 0.3, size=n)
    G = rng.normal(size=(n + 3, n))
    Gx = G @ x0
    lo, up = Gx - rng.uniform(0.05, 1.0, n + 3), Gx + rng.uniform(0.05, 1.0, n + 3)
    lo[1], up[2] = -np.inf, np.inf
    lo[0] = up[0] = Gx[0]
    M = rng.normal(size=(n, n)) * np.logspace(0, -2, n)
    P = M.T @ M + 1e-3 * np.eye(n)
    q = 3.0 * rng.normal(size=n)
    q[-1] = big
    cones = (SOC((0, 1), 0.5),) if cone else ()
    return QP(P, q, G, lo, up, cones)


def maps(rng: np.random.Generator, qp: QP) -> dict[str, np.ndarray]:
    n = qp.n
    d = rng.uniform(0.1, 3.0, size=n)
    d[1] = d[0]  # a cone on (0, 1) needs one scale there
    d[-1] = 1e-3
    out = {"diagonal": diagonal(d), "whitening": whitening(qp.P, range(n), 0.0)}
    if not qp.cones:
        out["dense"] = rng.normal(size=(n, n)) + 3.0 * np.eye(n)
    return out


@pytest.mark.parametrize("name", ["clarabel", "osqp"])
@pytest.mark.parametrize("seed", range(6))
def test_transformed_solution_equals_the_untransformed_one(name: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    # duals of ~1000 keep OSQP from 1e-9 in 20000 iterations with or without a map
    qp = random_qp(rng, n=int(rng.integers(3, 7)), big=1000.0 if name == "clarabel" else 10.0)
    ref = make_solver("clarabel", "high_accuracy").solve(qp)
    plain = make_solver(name, "high_accuracy").solve(qp)
    assert ref.status is Status.SOLVED
    for label, T in maps(rng, qp).items():
        sol = restore_solution(make_solver(name, "high_accuracy").solve(transform_qp(qp, T)), T)
        assert sol.status.ok, label
        if plain.status.ok:
            np.testing.assert_allclose(sol.x, plain.x, atol=1e-6, err_msg=label)
        np.testing.assert_allclose(sol.x, ref.x, atol=1e-6, err_msg=label)
        np.testing.assert_allclose(sol.y, ref.y, atol=1e-5 * max(1.0, np.abs(ref.y).max()))
        assert sol.objective == pytest.approx(ref.objective, rel=1e-7, abs=1e-7)


@pytest.mark.parametrize("seed", range(4))
def test_cones_are_rescaled_with_their_rows(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    qp = random_qp(rng, cone=True)
    ref = make_solver("clarabel", "high_accuracy").solve(qp)
    assert ref.status is Status.SOLVED
    for label, T in maps(rng, qp).items():
        if label == "whitening":
            continue  # mixes (x0, x1) with the other variables: refused below
        tq = transform_qp(qp, T)
        assert tq.cones[0].bound == pytest.approx(0.5 / T[0, 0])
        sol = restore_solution(make_solver("clarabel", "high_accuracy").solve(tq), T)
        np.testing.assert_allclose(sol.x, ref.x, atol=1e-6)
        assert np.hypot(*sol.x[:2]) <= 0.5 + 1e-7


def test_maps_that_break_a_cone_or_are_singular_are_refused() -> None:
    qp = random_qp(np.random.default_rng(3), cone=True)
    with pytest.raises(SolverInputError, match="cone"):
        transform_qp(qp, whitening(qp.P, range(qp.n), 0.0))
    with pytest.raises(SolverInputError, match="cone"):
        transform_qp(qp, diagonal([1.0, 2.0, 1.0, 1.0]))
    with pytest.raises(SolverInputError, match="invertible"):
        transform_qp(random_qp(np.random.default_rng(4)), np.diag([1.0, 0.0, 1.0, 1.0]))


@pytest.mark.parametrize("name", ["clarabel", "osqp"])
def test_infeasible_and_unbounded_problems_keep_their_status(name: str) -> None:
    rng = np.random.default_rng(5)
    base = random_qp(rng)
    A = np.vstack([base.A, base.A[3]])  # row 3 again with a disjoint interval
    lo = np.append(base.l, base.u[3] + 1.0)
    infeasible = QP(base.P, base.q, A, lo, np.append(base.u, np.inf))
    P = np.diag([1.0, 1.0, 0.0])  # free direction x2 with a linear cost: unbounded
    unbounded = QP(P, np.array([0.1, 0.2, -1.0]), np.eye(3)[:2], -np.ones(2), np.ones(2))
    for qp, status in [(infeasible, Status.PRIMAL_INFEASIBLE),
                       (unbounded, Status.DUAL_INFEASIBLE)]:
        assert make_solver(name).solve(qp).status is status
        T = diagonal(rng.uniform(0.01, 5.0, size=qp.n))
        sol = restore_solution(make_solver(name).solve(transform_qp(qp, T)), T)
        assert sol.status is status and sol.x is None


def test_stacked_arrays_transform_like_single_problems() -> None:
    rng = np.random.default_rng(6)
    qps = [controller_qp(rng, "rows") for _ in range(5)]
    P, q, A = (np.stack([getattr(p, k) for p in qps]) for k in ("P", "q", "A"))
    T = np.stack([whitening(p.P, (0, 1, 2), 0.0) @ diagonal([1, 1, 1, 0.01]) for p in qps])
    Ps, qs, As = transform_arrays(T, P, q, A)
    for i, qp in enumerate(qps):
        one = transform_qp(qp, T[i])
        np.testing.assert_allclose(Ps[i], one.P, atol=1e-12)
        np.testing.assert_allclose(qs[i], one.q, atol=1e-12)
        np.testing.assert_allclose(As[i], one.A, atol=1e-12)
        np.testing.assert_allclose(one.P[:3, :3], np.eye(3), atol=1e-9)  # whitened block


def test_whitening_only_above_the_threshold_and_never_without_a_factor() -> None:
    good = np.diag([1.0, 2.0, 3.0])
    bad = np.diag([1.0, 1e-4, 1.0])
    T = whitening(np.stack([good, bad]), (0, 1, 2), 100.0)
    np.testing.assert_array_equal(T[0], np.eye(3))
    np.testing.assert_allclose(T[1].T @ bad @ T[1], np.eye(3), atol=1e-12)
    singular = np.diag([1.0, 0.0, 1.0])  # no factor: the identity, for that problem only
    T2 = whitening(np.stack([bad, singular]), (0, 1, 2))
    np.testing.assert_allclose(T2[0].T @ bad @ T2[0], np.eye(3), atol=1e-12)
    np.testing.assert_array_equal(T2[1], np.eye(3))
    np.testing.assert_array_equal(whitening(singular, (0, 1, 2)), np.eye(3))
