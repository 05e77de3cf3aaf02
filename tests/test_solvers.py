"""Back-ends of `solvers` against each other, a closed form and KKT conditions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from solvers import (
    QP,
    SOC,
    Status,
    available,
    circumscribed_gap,
    inscribed_kgon_rows,
    kkt_residuals,
    make_solver,
    replace_cones,
)
from solvers.bench import controller_qp

LIBS = {"osqp": "osqp", "clarabel": "clarabel", "cvxpy-clarabel": "cvxpy",
        "cvxpy-osqp": "cvxpy", "casadi-qpoases": "casadi", "casadi-osqp": "casadi",
        "casadi-daqp": "casadi", "lstsq": "numpy"}
ROW_BACKENDS = [b for b in available() if b != "lstsq"]
CONE_BACKENDS = ["clarabel", "cvxpy-clarabel"]


def solver(name: str, profile: str = "high_accuracy"):
    pytest.importorskip(LIBS.get(name, "numpy"))
    return make_solver(name, profile)


def random_pd(rng: np.random.Generator, n: int) -> np.ndarray:
    M = rng.normal(size=(n, n))
    return M.T @ M + 0.1 * np.eye(n)


def unconstrained_qps(seed: int = 0, count: int = 12) -> list[QP]:
    rng = np.random.default_rng(seed)
    return [QP(random_pd(rng, n), rng.normal(size=n)) for n in rng.integers(3, 9, size=count)]


def constrained_qp(rng: np.random.Generator, n: int) -> QP:
    """Box rows on every variable, general two-sided / one-sided rows and one equality;
    feasible by construction (built around a random point x0)."""
    x0 = rng.uniform(-0.5, 0.5, size=n)
    G = rng.normal(size=(n + 3, n))
    Gx = G @ x0
    lo = Gx - rng.uniform(0.05, 1.0, size=n + 3)
    up = Gx + rng.uniform(0.05, 1.0, size=n + 3)
    lo[1] = -np.inf
    up[2] = np.inf
    lo[0] = up[0] = Gx[0]
    A = np.vstack([np.eye(n), G])
    lo = np.concatenate([np.full(n, -1.0), lo])
    up = np.concatenate([np.full(n, 1.0), up])
    return QP(random_pd(rng, n), 5.0 * rng.normal(size=n), A, lo, up)


def constrained_qps(seed: int = 1, count: int = 8) -> list[QP]:
    rng = np.random.default_rng(seed)
    return [constrained_qp(rng, int(n)) for n in rng.integers(3, 9, size=count)]


@pytest.mark.parametrize("name", available())
def test_unconstrained_equals_lstsq(name: str) -> None:
    s, ref = solver(name), make_solver("lstsq")
    for qp in unconstrained_qps():
        got, want = s.solve(qp), ref.solve(qp)
        assert want.status is Status.SOLVED
        assert got.status.ok, got.info
        np.testing.assert_allclose(got.x, want.x, atol=1e-8, rtol=1e-8)
        assert got.objective == pytest.approx(want.objective, abs=1e-8, rel=1e-8)
        assert got.backend == name


def test_constrained_reference_satisfies_kkt_and_scipy() -> None:
    from scipy.optimize import minimize

    ref = solver("clarabel")
    for qp in constrained_qps()[:4]:
        sol = ref.solve(qp)
        assert sol.status.ok
        r = kkt_residuals(qp, sol.x, sol.y)
        assert max(r.values()) < 1e-7, r
        eq = qp.l == qp.u
        up = ~eq & np.isfinite(qp.u)
        lo = ~eq & np.isfinite(qp.l)
        G = np.vstack([-qp.A[up], qp.A[lo]])
        h = np.concatenate([qp.u[up], -qp.l[lo]])
        cons = [{"type": "ineq", "fun": lambda x, G=G, h=h: G @ x + h, "jac": lambda x, G=G: G},
                {"type": "eq", "fun": lambda x, qp=qp, eq=eq: qp.A[eq] @ x - qp.l[eq],
                 "jac": lambda x, qp=qp, eq=eq: qp.A[eq]}]
        res = minimize(lambda x, qp=qp: 0.5 * x @ qp.P @ x + qp.q @ x, np.zeros(qp.n),
                       jac=lambda x, qp=qp: qp.P @ x + qp.q, constraints=cons, method="SLSQP",
                       options={"ftol": 1e-12, "maxiter": 500})
        assert res.success, res.message
        np.testing.assert_allclose(res.x, sol.x, atol=1e-5)


@pytest.mark.parametrize("name", ROW_BACKENDS)
def test_constrained_backends_agree(name: str) -> None:
    s, ref = solver(name), make_solver("clarabel", "high_accuracy")
    for qp in constrained_qps():
        got, want = s.solve(qp), ref.solve(qp)
        assert got.status.ok, (got.status, got.info)
        np.testing.assert_allclose(got.x, want.x, atol=1e-5)
        r = kkt_residuals(qp, got.x, got.y)  # also checks the dual sign convention
        assert max(r.values()) < 1e-5, r


@pytest.mark.parametrize("name", ROW_BACKENDS)
def test_larger_dense_qp(name: str) -> None:
    rng = np.random.default_rng(21)
    qp = constrained_qp(rng, 50)
    got, want = solver(name).solve(qp), make_solver("clarabel", "high_accuracy").solve(qp)
    assert got.status.ok, (got.status, got.info)
    np.testing.assert_allclose(got.x, want.x, atol=1e-5)
    assert max(kkt_residuals(qp, got.x, got.y).values()) < 1e-5


@pytest.mark.parametrize("name", ROW_BACKENDS)
def test_infeasible_is_reported(name: str) -> None:
    n = 3
    A = np.vstack([np.eye(n), np.ones((1, n))])
    lo = np.concatenate([np.full(n, -1.0), [n + 1.0]])  # sum(x) >= 4 with x <= 1
    up = np.concatenate([np.full(n, 1.0), [np.inf]])
    sol = solver(name, "default").solve(QP(np.eye(n), np.ones(n), A, lo, up))
    assert not sol.status.ok and sol.x is None
    if not name.startswith("casadi"):
        assert sol.status is Status.PRIMAL_INFEASIBLE, sol.info


@pytest.mark.parametrize("name", available())
def test_unbounded_is_never_solved(name: str) -> None:
    sol = solver(name, "default").solve(QP(np.zeros((3, 3)), np.array([1.0, -2.0, 0.5])))
    assert not sol.status.ok, sol.info
    if name in ("lstsq", "osqp", "clarabel", "cvxpy-clarabel", "cvxpy-osqp"):
        assert sol.status is Status.DUAL_INFEASIBLE, sol.info


def cone_qp(rng: np.random.Generator, v_max: float = 1.0) -> QP:
    """The controller's QP with the speed cone, pulled outside the disc."""
    qp = controller_qp(rng, "rows", v_max=v_max)
    q = qp.q.copy()
    q[:2] -= qp.P[:2, :2] @ (3.0 * rng.normal(size=2))
    return QP(qp.P, q, qp.A, qp.l, qp.u, (SOC((0, 1), v_max),))


def test_cone_clarabel_and_cvxpy_agree() -> None:
    a, b = solver("clarabel"), solver("cvxpy-clarabel")
    rng = np.random.default_rng(3)
    active = 0
    for _ in range(6):
        qp = cone_qp(rng)
        sa, sb = a.solve(qp), b.solve(qp)
        assert sa.status.ok and sb.status.ok
        np.testing.assert_allclose(sa.x, sb.x, atol=1e-6)
        assert np.linalg.norm(sa.x[:2]) <= 1.0 + 1e-7
        active += np.linalg.norm(sa.x[:2]) > 1.0 - 1e-6
    assert active >= 3  # the cone matters in most cases


def test_cone_projection_closed_form() -> None:
    qp = QP(np.eye(3), -np.array([2.0, 1.0, 0.3]), cones=(SOC((0, 1), 1.0),))
    for name in CONE_BACKENDS:
        x = solver(name).solve(qp).x
        np.testing.assert_allclose(x, [2 / np.sqrt(5), 1 / np.sqrt(5), 0.3], atol=1e-7)
    for name in ("osqp", "cvxpy-osqp", "casadi-qpoases"):
        assert solver(name).solve(qp).status is Status.UNSUPPORTED


def test_kgon_with_osqp_inscribed_circumscribed_and_convergence() -> None:
    """Inscribed K-gon: inside the cone, objective above the cone optimum; circumscribed:
    violation below the closed-form gap, objective below. Both objectives converge like
    1/K^2 and x like 1/K (a polygon optimum can sit at a vertex, up to an edge away)."""
    rng = np.random.default_rng(5)
    ref, osqp = solver("clarabel"), solver("osqp")
    tested = 0
    while tested < 3:
        qp = cone_qp(rng)
        exact = ref.solve(qp)
        if np.linalg.norm(exact.x[:2]) < 1.0 - 1e-6:
            continue  # cone inactive: nothing to approximate
        tested += 1
        gaps, circ_obj = [], []
        for k in (8, 16, 32, 64, 128):
            ins = osqp.solve(replace_cones(qp, k, "inscribed"))
            cir = osqp.solve(replace_cones(qp, k, "circumscribed"))
            assert ins.status.ok and cir.status.ok
            G, _, up = inscribed_kgon_rows((0, 1), 1.0, k, qp.n)
            assert (G @ ins.x <= up + 1e-7).all()  # inside the polygon
            assert np.linalg.norm(ins.x[:2]) <= 1.0 + 1e-7  # hence inside the cone
            assert np.linalg.norm(cir.x[:2]) - 1.0 <= circumscribed_gap(1.0, k) + 1e-7
            assert cir.objective <= exact.objective + 1e-6 <= ins.objective + 2e-6
            assert np.abs(ins.x - exact.x).max() <= 2 * np.pi / k
            gaps.append(ins.objective - cir.objective)
            circ_obj.append(cir.objective)
        assert all(b >= a - 1e-7 for a, b in itertools.pairwise(circ_obj))  # nested polygons
        assert gaps[-1] <= gaps[0] / 50 + 1e-7


@pytest.mark.parametrize("name", ["osqp", "clarabel"])
def test_update_path_matches_fresh_solvers(name: str) -> None:
    rng = np.random.default_rng(7)
    cached = solver(name)
    seq = [controller_qp(rng, "rows") for _ in range(12)]
    seq[6:6] = [controller_qp(rng, "unconstrained")]  # another shape, then back
    sols = [cached.solve(qp) for qp in seq]
    for i, (qp, sol) in enumerate(zip(seq, sols)):
        fresh = solver(name).solve(qp)
        assert sol.status.ok and fresh.status.ok
        np.testing.assert_allclose(sol.x, fresh.x, atol=1e-6)
        first = i in (0, 6)
        assert sol.info["cache_hit"] is (not first)
        assert (sol.build_time_s > 0) if first else (sol.build_time_s == 0.0)
        assert fresh.build_time_s > 0 and not fresh.info["cache_hit"]


def test_osqp_update_path_does_not_depend_on_the_previous_problem() -> None:
    """A cached OSQP solver restarts ADMM from its initial rho: without warm starts
    (`realtime`) each answer and its iteration count equal a fresh solver's, whatever was
    solved before; with them (`default`) only the path differs."""
    rng = np.random.default_rng(5)
    seq = [controller_qp(rng, "rows") for _ in range(10)]
    for profile in ("realtime", "default"):
        cached = solver("osqp", profile)
        for qp in seq:
            sol, fresh = cached.solve(qp), solver("osqp", profile).solve(qp)
            assert sol.status is fresh.status
            if profile == "realtime":
                assert sol.iterations == fresh.iterations
            np.testing.assert_allclose(sol.x, fresh.x, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["osqp", "clarabel", "casadi-daqp", "cvxpy-clarabel"])
def test_batch_equals_loop(name: str) -> None:
    rng = np.random.default_rng(11)
    case = "rows+cone" if name == "cvxpy-clarabel" else "rows"
    qps = [controller_qp(rng, case) for _ in range(5)] + unconstrained_qps(2, 3)
    s = solver(name)
    for _ in range(2):  # build, then the update path
        batch = s.solve_batch(qps)
        assert [b.status.ok for b in batch] == [True] * len(qps)
        for qp, b in zip(qps, batch):
            np.testing.assert_allclose(b.x, solver(name).solve(qp).x, atol=1e-6)


@pytest.mark.parametrize("name", ["osqp", "clarabel"])
def test_batch_with_an_infeasible_member_falls_back(name: str) -> None:
    rng = np.random.default_rng(12)
    s_row = np.array([[0.0, 0.0, 0.0, 1.0]])  # an extra row s <= c: c = -1 contradicts s >= 0
    qps = [controller_qp(rng, "rows") for _ in range(4)]
    qps = [QP(q.P, q.q, np.vstack([q.A, s_row]), np.append(q.l, -np.inf),
              np.append(q.u, -1.0 if i == 2 else 100.0)) for i, q in enumerate(qps)]
    out = solver(name).solve_batch(qps)
    assert [s.status for s in out] == [Status.SOLVED, Status.SOLVED, Status.PRIMAL_INFEASIBLE,
                                       Status.SOLVED]


@pytest.mark.parametrize("name", ["osqp", "casadi-osqp", "casadi-qpoases", "casadi-daqp",
                                  "cvxpy-osqp"])
def test_backends_print_nothing(name: str, capfd: pytest.CaptureFixture[str]) -> None:
    s = solver(name, "default")
    capfd.readouterr()
    rng = np.random.default_rng(13)
    qp = QP(np.eye(2), np.array([-0.1, -0.1]), np.ones((1, 2)), None, np.array([10.0]))
    for q in [qp, controller_qp(rng, "rows"), QP(np.eye(2), -np.ones(2))]:
        s.solve(q)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
