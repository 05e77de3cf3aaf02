"""`solvers` API: input validation, registry, settings, profile summary, polygons, imports."""

from __future__ import annotations

import ast
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import solvers
from solvers import (
    QP,
    SOC,
    DuplicateSolverError,
    Settings,
    Solution,
    Solver,
    SolverInputError,
    Status,
    UnknownSolverError,
    available,
    circumscribed_kgon_rows,
    inscribed_kgon_rows,
    make_solver,
    register,
    replace_cones,
    summarize,
)

I2 = np.eye(2)
BASE = {"P": I2, "q": np.zeros(2)}


@pytest.mark.parametrize(
    "kwargs, text",
    [
        ({"P": np.array([[np.nan, 0], [0, 1]]), "q": np.zeros(2)}, "finite"),
        ({"P": I2, "q": np.array([0.0, np.inf])}, "finite"),
        ({"P": np.ones((2, 3)), "q": np.zeros(2)}, "square"),
        ({"P": I2, "q": np.zeros(3)}, "q must have shape"),
        ({"P": np.array([[1.0, 2.0], [0.0, 1.0]]), "q": np.zeros(2)}, "symmetric"),
        ({**BASE, "A": np.ones((1, 3))}, "A must have shape"),
        ({**BASE, "A": np.ones((2, 2)), "l": np.zeros(3)}, "l must have shape"),
        ({**BASE, "A": np.ones((1, 2)), "l": [1.0], "u": [0.0]}, "l <= u violated"),
        ({**BASE, "A": np.ones((1, 2)), "l": [np.nan]}, "NaN"),
        ({**BASE, "A": np.ones((1, 2)), "u": [-np.inf]}, "u must be > -inf"),
        ({**BASE, "A": [[np.nan, 1.0]]}, "A must be finite"),
        ({**BASE, "l": np.zeros(1)}, "without A"),
        ({**BASE, "cones": (SOC((0, 2), 1.0),)}, "SOC rows"),
        ({**BASE, "cones": (SOC((0, 0), 1.0),)}, "SOC rows"),
        ({**BASE, "cones": (SOC((0, 1), -1.0),)}, "SOC bound"),
    ],
)
def test_invalid_input_raises(kwargs: dict, text: str) -> None:
    with pytest.raises(SolverInputError, match=text):
        QP(**kwargs)
    assert issubclass(SolverInputError, ValueError)


def test_qp_defaults_and_properties() -> None:
    qp = QP(I2, [1, 2], [[1, 0]], None, [3])
    assert qp.n == 2 and qp.m == 1 and qp.l[0] == -np.inf and qp.q.dtype == float
    assert QP(I2, np.zeros(2)).m == 0


def test_unknown_backend_lists_names() -> None:
    with pytest.raises(UnknownSolverError) as info:
        make_solver("gurobi")
    for name in available():
        assert name in str(info.value)
    with pytest.raises(UnknownSolverError, match="wrong answers"):
        make_solver("casadi-qrqp")
    with pytest.raises(UnknownSolverError, match="segfault"):
        make_solver("casadi-hpipm")


def test_refused_casadi_plugins() -> None:
    pytest.importorskip("casadi")
    from solvers.casadi_ import CasadiSolver

    for plugin in ("qrqp", "hpipm"):
        with pytest.raises(ValueError, match="refused"):
            CasadiSolver(plugin=plugin)


def test_registry_rejects_duplicates_and_builds_all() -> None:
    before = available()
    with pytest.raises(DuplicateSolverError, match="osqp"):
        register("osqp", lambda s: make_solver("lstsq", s))
    assert available() == before
    assert {"lstsq", "osqp", "clarabel", "cvxpy-clarabel", "cvxpy-osqp", "casadi-qpoases",
            "casadi-osqp", "casadi-daqp"} <= set(before)
    s = make_solver("lstsq", Settings(eps_abs=1e-3))
    assert isinstance(s, Solver) and s.settings.eps_abs == 1e-3 and s.name == "lstsq"


def test_settings_profiles() -> None:
    assert Settings.profile("default") == Settings()
    rt, hi = Settings.profile("realtime"), Settings.profile("high_accuracy")
    assert rt.eps_abs > Settings().eps_abs and rt.max_iter < Settings().max_iter
    assert hi.eps_abs == hi.eps_rel == 1e-9
    with pytest.raises(ValueError, match="realtime"):
        Settings.profile("fast")
    assert make_solver("lstsq", "realtime").settings == rt
    for bad in ({"eps_abs": 0.0}, {"max_iter": 0}, {"time_limit_s": -1.0}):
        with pytest.raises(ValueError):
            Settings(**bad)


def test_status_ok() -> None:
    assert {s for s in Status if s.ok} == {Status.SOLVED, Status.SOLVED_INACCURATE}


def test_lstsq_cases() -> None:
    s = make_solver("lstsq")
    singular = QP(np.diag([1.0, 0.0]), np.array([-1.0, 0.0]))
    sol = s.solve(singular)
    assert sol.status is Status.SOLVED and np.allclose(sol.x, [1.0, 0.0])
    assert "not unique" in sol.info["message"]
    assert s.solve(QP(np.diag([1.0, 0.0]), np.array([0.0, 1.0]))).status is \
        Status.DUAL_INFEASIBLE
    assert s.solve(QP(np.diag([1.0, -1.0]), np.zeros(2))).status is Status.INVALID_PROBLEM
    rows = s.solve(QP(I2, np.zeros(2), np.ones((1, 2)), None, [1.0]))
    assert rows.status is Status.UNSUPPORTED and "unconstrained" in rows.info["message"]
    assert rows.x is None


@pytest.mark.parametrize("name", ["osqp", "cvxpy-clarabel"])
def test_nonconvex_is_invalid(name: str) -> None:
    pytest.importorskip(name.split("-")[0])
    qp = QP(np.diag([1.0, -1.0]), np.zeros(2), np.eye(2), -np.ones(2), np.ones(2))
    s = make_solver(name)
    assert s.solve(qp).status is Status.INVALID_PROBLEM
    ok = s.solve(QP(I2, -np.ones(2), np.eye(2), -np.ones(2), np.full(2, 0.5)))
    assert ok.status.ok and np.allclose(ok.x, 0.5, atol=1e-5)  # the solver is still usable


def test_kkt_check_rejects_a_fake_success() -> None:
    from solvers.kkt import kkt_ok

    qp = QP(np.zeros((2, 2)), -np.ones(2))  # unbounded: qpOASES said "Successful return."
    assert not kkt_ok(qp, np.full(2, 6.4e12), None, 1e-6)
    good = QP(I2, -np.ones(2), np.eye(2), None, np.full(2, 0.5))
    assert kkt_ok(good, np.full(2, 0.5), np.full(2, 0.5), 1e-9)
    assert not kkt_ok(good, np.full(2, 0.5), np.full(2, -0.5), 1e-3)  # wrong dual sign


def _sol(t: float, status: Status = Status.SOLVED, it: int | None = 3,
         build: float = 0.0) -> Solution:
    return Solution(x=None, status=status, iterations=it, solve_time_s=t, build_time_s=build)


def test_summarize() -> None:
    sols = [_sol(t * 1e-6, build=1e-3 if t == 1 else 0.0) for t in range(1, 101)]
    sols.append(_sol(50e-6, Status.MAX_ITER, it=None))
    s = summarize(sols)
    assert s["n"] == 101 and s["failures"] == 1
    assert s["status_counts"] == {"SOLVED": 100, "MAX_ITER": 1}
    assert s["build_time_total_s"] == pytest.approx(1e-3)
    assert s["solve_median_s"] == pytest.approx(50e-6)
    assert s["solve_p95_s"] == pytest.approx(np.percentile([*range(1, 101), 50], 95) * 1e-6)
    t = np.array([*range(1, 101), 50]) * 1e-6
    assert s["solve_sgm_s"] == pytest.approx(np.exp(np.log(t + 1e-5).mean()) - 1e-5)
    assert s["iterations_median"] == 3
    assert math.isnan(summarize([])["solve_median_s"])


def test_polygons() -> None:
    k, bound = 12, 2.0
    G, lo, up = inscribed_kgon_rows((1, 2), bound, k, 4)
    assert G.shape == (k, 4) and np.all(lo == -np.inf) and np.all(G[:, [0, 3]] == 0)
    t = 2 * np.pi * (np.arange(k) + 0.5) / k  # inscribed vertices lie on the circle
    verts = np.zeros((k, 4))
    verts[:, 1], verts[:, 2] = bound * np.cos(t), bound * np.sin(t)
    assert np.allclose((G @ verts.T).max(axis=0), up[0])
    Gc, _, uc = circumscribed_kgon_rows((1, 2), bound, k, 4)
    s = np.linspace(0, 2 * np.pi, 100)  # the circle is inside the circumscribed polygon
    circle = np.zeros((100, 4))
    circle[:, 1], circle[:, 2] = bound * np.cos(s), bound * np.sin(s)
    assert (Gc @ circle.T <= uc[:, None] + 1e-12).all()
    with pytest.raises(SolverInputError):
        inscribed_kgon_rows((0, 0), 1.0, 8, 3)
    with pytest.raises(SolverInputError):
        inscribed_kgon_rows((0, 1), 1.0, 2, 3)
    qp = QP(I2 * 2, np.zeros(2), np.eye(2), -np.ones(2), np.ones(2), (SOC((0, 1), 1.0),))
    poly = replace_cones(qp, 8)
    assert poly.m == 10 and not poly.cones


def test_import_is_light_and_independent() -> None:
    code = ("import sys, solvers; heavy = [m for m in ('osqp', 'clarabel', 'cvxpy', 'casadi',"
            " 'scipy', 'coord') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
    for path in pathlib.Path(solvers.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n == "coord" or n.startswith("coord.") for n in names), path


def test_bench_smoke() -> None:
    pytest.importorskip("osqp")
    from solvers.bench import run

    rows = run(n_problems=5, backends=["lstsq", "osqp"])
    assert {(r["backend"], r["case"]) for r in rows} == {
        ("lstsq", "unconstrained"), ("osqp", "unconstrained"), ("osqp", "rows"),
        ("osqp+kgon16", "rows+cone")}
    assert all(r["failures"] == 0 and r["solve_median_us"] > 0 for r in rows)
