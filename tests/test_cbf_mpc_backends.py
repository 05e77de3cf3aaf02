"""CBF-MPC NLP back-ends (`cbf_mpc.backends`): the same first control as IPOPT on recorded
sparse and dense NLPs, infeasible NLPs reported as such, FATROP's detected stage structure,
the registry and its errors."""

from __future__ import annotations

import numpy as np
import pytest

from coord.controllers import make_controller
from coord.controllers.cbf_mpc import backends
from coord.controllers.cbf_mpc.backends.base import Backend
from coord.errors import CoordError
from coord.sim.geometry import rectangle
from coord.sim.world import World

FAST = {"horizon": 6, "cbf_steps": 3}
TIGHT = {"ipopt.tol": 1e-8, "ipopt.acceptable_iter": 0, "ipopt.max_iter": 1000}
# 1 cm/s (1.25 % of v_max) on (vx, vy, omega): the default tolerances (1e-4 scaled for
# IPOPT / FATROP, tol_du 1e-4 for SQP) leave up to ~6e-3 between back-ends
TOL = 1e-2
VARIANTS = [("ipopt", {}), ("fatrop", {}), ("sqp", {}), ("sqp", {"qpsol": "qrqp"})]


def _cluster(spacing: float) -> World:
    """Four 0.4 m squares on a square of side `spacing`, each heading for the opposite
    corner: 1.8 m apart the neighbours are sensed but far (sparse); 0.6 m apart (0.2 m gaps)
    the barrier rows bind (dense)."""
    c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * spacing / 2
    w = World(polygons=[rectangle(0.4, 0.4)] * 4, poses=np.column_stack([c, np.zeros(4)]),
              targets=np.column_stack([-c, np.full(4, 0.5)]), v_max=np.full(4, 0.8),
              omega_max=np.full(4, 2.0), sensing_radius=np.full(4, 2.0),
              buffer=np.full(4, 0.1))
    w.velocities = np.column_stack([-0.3 * c, np.zeros(4)])
    w.dt = 0.1
    return w


def _recorded(world: World):
    """The first step's NLPs (robot, solver arguments) and the tight IPOPT first controls."""
    ref = make_controller("cbf_mpc", {**FAST, "solver_options": TIGHT})
    ref.reset(world, np.random.default_rng(0))
    ref.record_args = []
    cmd = ref.command(world, 0.0)
    assert all(c["success"] and c["slots"] == 3 for c in cmd.info.solver_calls)
    return ref.record_args, cmd.velocities


@pytest.fixture(scope="module", params=[1.8, 0.6], ids=["sparse", "dense"])
def recorded(request):
    world = _cluster(request.param)
    return world, *_recorded(world)


@pytest.mark.parametrize("name, options", VARIANTS, ids=["ipopt", "fatrop", "sqp-hpipm",
                                                         "sqp-qrqp"])
def test_every_backend_reaches_ipopts_first_control(recorded, name, options):
    world, problems, reference = recorded
    ctrl = make_controller("cbf_mpc", {**FAST, "nlp_solver": name, "solver_options": options})
    ctrl.reset(world, np.random.default_rng(0))
    for i, args in problems:
        prob = ctrl.problems[i]
        out = prob.backend.solve(prob.solvers["cold"], args, prob)
        if name == "sqp" and options and not out.ok:  # qrqp: SQP stalls on dense rows
            assert out.status == "MAX_ITER"
            continue
        assert out.ok and out.status in ("SOLVED", "SOLVED_INACCURATE"), out.native
        np.testing.assert_allclose(out.x[prob.u_idx[0]], reference[i], atol=TOL)


def _squeezed() -> World:
    """A slow square 0.06 m (inside the 0.1 m margin) from a square predicted to close in at
    0.15 m/s: no input meets the recovery rows."""
    sq = rectangle(0.4, 0.4)
    w = World(polygons=[sq, sq], poses=np.array([[0.0, 0.0, 0.0], [-0.46, 0.0, 0.0]]),
              targets=np.array([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),
              v_max=np.array([0.05, 0.8]), omega_max=np.array([0.2, 2.0]),
              sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.1))
    w.velocities = np.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0]])
    w.dt = 0.1
    return w


@pytest.mark.parametrize("name", ["ipopt", "fatrop", "sqp"])
def test_an_infeasible_nlp_is_reported_infeasible_and_the_robot_brakes(name):
    world = _squeezed()
    ctrl = make_controller("cbf_mpc", {**FAST, "nlp_solver": name})
    ctrl.reset(world, np.random.default_rng(0))
    cmd = ctrl.command(world, 0.0)
    call = cmd.info.solver_calls[0]
    assert not call["success"] and call["status"] == "PRIMAL_INFEASIBLE", call["return_status"]
    np.testing.assert_array_equal(cmd.velocities[0], 0.0)
    assert cmd.info.solver_calls[1]["success"]  # the free robot still solves


def test_fatrop_detects_the_stage_structure():
    """N stages of (x_k, v_k) = 6 states; controls u_k plus, on barrier steps, omega_k and
    one (lam, mu) set per slot; stage rows: X_0 = (pose, u_-1), the speed row, 4 rows per
    dual set."""
    world = _cluster(1.8)
    ctrl = make_controller("cbf_mpc", {**FAST, "nlp_solver": "fatrop"})
    ctrl.reset(world, np.random.default_rng(0))
    ctrl.command(world, 0.0)
    stats = ctrl.problems[0].solvers["cold"].stats()
    n, nc, slots, m = 6, 3, 3, 4  # horizon, barrier steps, slots, edges of a square
    sets = slots * (m + m)
    assert stats["N"] == n
    assert list(stats["nx"]) == [6] * (n + 1)
    assert list(stats["nu"]) == [3] + [3 + 1 + sets] * nc + [3] * (n - nc - 1) + [0]
    assert list(stats["ng"]) == [6 + 1] + [1 + 4 * slots] * nc + [1] * (n - nc - 1) + [0]


def test_fatrop_refuses_single_shooting():
    with pytest.raises(CoordError) as err:
        make_controller("cbf_mpc", {"nlp_solver": "fatrop", "shooting": "single"})
    assert err.value.field == "shooting"


def test_registry_names_and_errors():
    assert {"ipopt", "fatrop", "sqp"} <= set(backends.available())
    with pytest.raises(CoordError) as err:
        make_controller("cbf_mpc", {"nlp_solver": "snopt"})
    assert err.value.field == "nlp_solver" and "available: " in str(err.value)
    assert "\n" not in str(err.value) and "fatrop" in str(err.value)

    @backends.register("test-missing-plugin")
    class Missing(Backend):
        plugin = "no_such_casadi_plugin"

    assert "test-missing-plugin" in backends.names()
    assert "test-missing-plugin" not in backends.available()
    why = backends.problem("test-missing-plugin")
    assert "not built into this casadi" in why and "no_such_casadi_plugin" in why
    with pytest.raises(ValueError):
        backends.register("ipopt")(Missing)  # names are taken once


def test_profile_cbf_mpc_json_one_row_per_backend(capsys):
    import json

    from coord.cli import main
    rc = main(["profile", "--controller", "cbf_mpc", "--steps", "1", "--backend", "ipopt",
               "--backend", "fatrop", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    rows = [json.loads(line) for line in out.splitlines() if line.strip()]
    assert [r["backend"] for r in rows] == ["ipopt", "fatrop"]
    for r in rows:
        assert {"backend", "solve_median_s", "solve_p95_s", "build_s", "failures",
                "max_dev"} <= set(r)
        assert r["problems"] == 10 and 0 < r["solve_median_s"] <= r["solve_p95_s"]
    assert rows[0]["failures"] == 0 and rows[0]["max_dev"] < TOL  # step 0: sparse


def test_profile_unknown_nlp_backend_is_one_line(capsys):
    from coord.cli import main
    rc = main(["profile", "--controller", "cbf_mpc", "--backend", "snopt"])
    err = capsys.readouterr().err
    assert rc == 2 and "snopt" in err and "ipopt" in err and len(err.splitlines()) == 1


def test_jit_without_a_c_compiler_warns_and_keeps_the_interpreted_functions(monkeypatch):
    import shutil

    from coord.controllers.cbf_mpc.backends.base import jit_options
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert jit_options() == {}
    monkeypatch.setattr(shutil, "which", lambda name: f"/usr/bin/{name}")
    assert jit_options()["jit"] is True


def test_the_retired_key_solver_names_its_replacement():
    """`solver` was CBF-MPC's key before the back-ends; it is refused, naming `nlp_solver`."""
    from coord.controllers import make_controller
    from coord.errors import CoordError

    with pytest.raises(CoordError, match="renamed nlp_solver") as err:
        make_controller("cbf_mpc", {"solver": "ipopt"})
    assert err.value.field == "solver"
