"""Walls and the user in every controller's sensing; disturbances applied by the simulator;
bad input of the assistive scenario files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coord.cli import main
from coord.controllers import Command, known, make_controller
from coord.errors import CoordError
from coord.sim import scenarios
from coord.sim.attractors import AttractorConfig, DynamicAttractors, UserWalk
from coord.sim.disturbances import Disturbances, Event
from coord.sim.geometry import rectangle
from coord.sim.loop import simulate
from coord.sim.scenarios.rooms import room_walls
from coord.sim.world import UserDisc, World

ROOT = Path(__file__).resolve().parents[1]
CLEAR = ROOT / "scenarios" / "clear_way.toml"
ROOM = ROOT / "scenarios" / "room_reconfig.toml"
FAST = {"cbf_mpc": {"horizon": 4, "barrier_steps": 2}}


def _piece(pose, target, walls=True) -> World:
    w = World(polygons=[rectangle(0.5, 0.45)], poses=np.array([pose], float),
              targets=np.array([target], float), v_max=np.array([0.6]),
              omega_max=np.array([2.0]), sensing_radius=np.array([2.0]),
              buffer=np.array([0.15]), edge_points="midpoints", dt=0.05)
    if walls:
        w.walls = room_walls((-3.0, 3.0, -2.0, 2.0), 0.5)
        w.workspace = (-3.0, 3.0, -2.0, 2.0)
    return w


def _ctrl(method):
    kw = {k: v for k, v in FAST.get(method, {}).items()}
    try:
        return make_controller(method, kw)
    except CoordError:
        return make_controller(method)


@pytest.mark.parametrize("method", known())
def test_a_piece_next_to_a_wall_is_never_commanded_into_it(method):
    # the target lies behind the top wall: attraction pulls the piece into it
    w = _piece((0.0, 1.55, 0.0), (0.0, 2.6, 0.0))
    ctrl = _ctrl(method)
    ctrl.reset(w, np.random.default_rng(0))
    ep = simulate(w, ctrl, 0.05, 40)
    assert ep.record["outcome"] != "collision", ep.record
    assert ep.record["collided_with"] is None
    assert ep.record["min_clearance_m"] > 0.0
    top = w.poses[0, 1] + 0.225  # the piece's top edge stays below the wall's face
    assert top < 2.0


@pytest.mark.parametrize("method", known())
def test_every_method_senses_the_user_and_moves_out_of_its_way(method):
    w = _piece((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    w.user = UserDisc(0.25, np.array([-2.0, 0.05]), np.zeros(2))
    w.user_goal = np.array([2.5, 0.05])
    w.processes = [DynamicAttractors(w, AttractorConfig(), dynamic=False),
                   UserWalk(w, w.user_goal, 0.5)]
    ctrl = _ctrl(method)
    ctrl.reset(w, np.random.default_rng(0))
    ep = simulate(w, ctrl, 0.05, 60 if method == "cbf_mpc" else 120)
    rec = ep.record
    assert rec["displacement_max_m"] > 0.1, rec  # the piece left its target for the user
    if method not in ("dsm", "safe_hdsm"):  # these only modulate (no repulsion acts at rest:
        assert rec["collided_with"] is None, rec  # the user, faster than (I - M) u, catches up)


def test_vpfm_qp_moves_a_piece_in_the_users_path_away_without_contact():
    w = _piece((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    w.user = UserDisc(0.25, np.array([-1.2, 0.0]), np.zeros(2))
    w.user_goal = np.array([2.5, 0.0])
    w.processes = [DynamicAttractors(w, AttractorConfig(), dynamic=False),
                   UserWalk(w, w.user_goal, 0.5)]
    ctrl = make_controller("vpfm_qp")
    ctrl.reset(w, np.random.default_rng(0))
    ep = simulate(w, ctrl, 0.05, 100, keep_trajectory=True)
    assert ep.record["collided_with"] is None
    assert ep.record["user_clearance_min_m"] > 0.0
    # the piece moves away from the approaching user (ahead of it, on its line)
    x = ep.trajectory[:, 0, 0]
    assert x[40] > 0.5 and np.all(np.diff(x) >= -1e-12)
    gap = np.hypot(*(ep.user - ep.trajectory[:, 0, :2]).T)
    assert gap.min() > 0.25 + 0.225


class _Still:
    """A controller that always commands (0.1, 0, 0): what moves beyond that is the simulator's."""

    name = "still"

    def reset(self, world, rng):
        pass

    def command(self, world, t):
        return Command(np.tile([0.1, 0.0, 0.0], (world.n, 1)))


def test_disturbances_are_applied_by_the_simulator():
    w = _piece((0.0, 0.0, 0.0), (5.0, 0.0, 0.0), walls=False)
    w.polygons.append(rectangle(0.5, 0.45))
    w = World(polygons=[rectangle(0.5, 0.45)] * 2, poses=np.array([[0, 0, 0], [0, 2, 0.0]]),
              targets=np.array([[9, 0, 0], [9, 2, 0.0]]), v_max=np.full(2, 0.6),
              omega_max=np.full(2, 2.0), sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.15))
    w.processes = [Disturbances([Event("push", 0, 0.0, 1.0, 0.2, np.pi / 2),
                                 Event("stop", 1, 0.0, 1.0, 0.0, 0.0)])]
    ep = simulate(w, _Still(), 0.1, 20, keep_trajectory=True)
    tr = ep.trajectory
    assert np.allclose(tr[10, 0, :2], [0.1, 0.2])  # commanded 0.1 m/s x plus 0.2 m/s y
    assert np.allclose(tr[10, 1, :2], [0.0, 2.0])  # held still during the stop
    assert np.allclose(tr[20, 1, :2], [0.1, 2.0])  # then moves as commanded
    assert [d["kind"] for d in ep.record["disturbances"]] == ["push", "stop"]


def test_random_disturbance_schedules_are_seeded():
    sc = scenarios.load(ROOM, {"disturbances": "random", "layout": "random"})

    def events(seed):
        w = scenarios.build(sc, np.random.default_rng(seed))
        return w.poses.copy(), [e for p in w.processes for e in p.events]

    (p1, e1), (p2, e2), (p3, e3) = events(1), events(1), events(2)
    assert np.array_equal(p1, p2) and e1 == e2 and len(e1) == sc.n_disturbances
    assert e1 != e3 and not np.array_equal(p1, p3)
    for e in e1:
        assert sc.disturbance_window[0] <= e.t <= sc.disturbance_window[1]
        assert e.kind in ("push", "pull", "stop")
    none = scenarios.build(scenarios.load(ROOM), np.random.default_rng(1))
    assert none.processes == []


def test_recovery_time_is_measured_from_the_end_of_the_event():
    sc = scenarios.load(ROOM, {"events": [{"kind": "push", "piece": 0, "t": 40.0,
                                           "duration": 1.0, "speed": 0.3, "angle": 0.0}]})
    from coord.experiments.run import run_episode

    rec = run_episode(sc, "vpfm", 1).record
    assert rec["outcome"] == "converged" and rec["t_conv_s"] > 41.0
    (d,) = rec["disturbances"]
    assert d["recovery_s"] is not None and 0.0 < d["recovery_s"] <= rec["t_conv_s"] - 41.0 + 1e-9


@pytest.mark.parametrize("path, sets, field", [
    (CLEAR, ["user_y=[-3.0, 1.0]"], "user_y"),
    (CLEAR, ["user_x=[-6.0, 3.75]"], "user_x"),
    (CLEAR, ["attractors=moving"], "attractors"),
    (CLEAR, ["avoid_side=left"], "avoid_side"),
    (CLEAR, ["user_x=[-2.7, 3.75]"], "user_x"),  # its start disc 0.1 m from a table: < buffer
    (CLEAR, ["pieces=[[0.6, 0.55, 0.0, 0.0, 0.0], [0.5, 0.45, 0.3, 0.1, 0.0]]"], "pieces"),
    (ROOM, ["disturbance_duration=[-1.0, 2.0]"], "disturbance_duration"),
    (ROOM, ['events=[{kind = "push", piece = 0, t = 1.0, duration = -2.0}]'],
     "events[0].duration"),
    (ROOM, ["targets=[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [1.0, 1.0, 0.0], [-1.0, -1.0, 0.0]]"],
     "targets"),
])
def test_bad_input_is_one_line_naming_file_field_and_problem(path, sets, field, capsys):
    args = ["run", str(path), "--method", "vpfm", "--seed", "0"]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(path) in err and f": {field}: " in err, err


def test_the_animation_has_the_expected_number_of_frames(tmp_path):
    from PIL import Image

    from coord.analysis.animate import animate_episode, frame_steps
    from coord.experiments.run import run_episode

    sc = scenarios.load(CLEAR, {"t_max": 1.0, "attractors": "dynamic"})
    ep = run_episode(sc, "vpfm", 3, keep_trajectory=True)
    assert len(ep.trajectory) == 21 and ep.user.shape == (21, 2) and ep.targets.shape[0] == 21
    for max_frames, expected in ((300, 21), (8, 8)):
        path = tmp_path / f"ep{max_frames}.gif"
        assert animate_episode(ep, path, max_frames=max_frames) == expected
        with Image.open(path) as im:
            assert im.n_frames == expected
            size = im.size
    with Image.open(tmp_path / "ep300.gif") as im:
        assert im.size == size  # a fixed figure size
    steps = frame_steps(1601, 300)
    assert len(steps) == 300 and steps[0] == 0 and steps[-1] == 1600


def test_cli_run_with_json_and_animate(tmp_path, capsys):
    import json

    gif = tmp_path / "room.gif"
    args = ["run", str(ROOM), "--method", "vpfm", "--seed", "3", "--set", "layout=random",
            "--set", "disturbances=random", "--set", "t_max=2.0", "--json", "--animate", str(gif)]
    assert main(args) == 0
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rec["collided_with"] is None and len(rec["disturbances"]) == 3
    assert gif.stat().st_size > 0


def test_bench_has_the_clear_way_case():
    from coord.diagnostics import bench

    (case,) = bench.select_cases(["clear_way_18"])
    row = bench.time_case(case, "vpfm", steps=5)
    assert row["n_robots"] == 18 and row["steps"] == 5 and row["tpi_median_s"] > 0


def _lane_world(user_at=(-1.2, 0.0), velocity=(0.5, 0.0)):
    w = _piece((0.0, 0.05, 0.0), (0.0, 0.05, 0.0))
    w.user = UserDisc(0.25, np.array(user_at, float), np.array(velocity, float))
    w.user_goal = np.array([2.5, 0.0])
    return w


def test_user_lane_rows_push_the_points_in_the_users_stretch_to_their_robots_side():
    from coord.controllers.qp import constraints
    from coord.sim.proximity import sense

    (block,) = constraints.make_blocks([{"name": "user_lane", "look_ahead": 2.0}])
    names = ("vx", "vy", "omega", "s", "s_lane")
    w = _lane_world(user_at=(-0.9, 0.0))
    ctx = constraints.Context(w, sense(w), {n: k for k, n in enumerate(names)}, len(names),
                              False)
    rows = block.rows(ctx)
    pts = w.control_world()
    inside = (pts[:, 0] >= -0.9) & (pts[:, 0] <= -0.9 + 1.0)  # 2 s at 0.5 m/s ahead
    assert len(rows.lo) == inside.sum() > 0
    # every row: e = +y (the piece's reference is left of the path), its own slack only
    assert np.allclose(rows.a[:, 1], 1.0) and np.allclose(rows.a[:, 0], 0.0)
    assert np.allclose(rows.a[:, 4], 1.0) and np.allclose(rows.a[:, 3], 0.0)
    lateral = np.sort(pts[inside, 1] - 0.25)  # d = y - R, nearest first after sorting
    assert np.allclose(np.sort(-rows.lo), np.sort(0.5 * (lateral - 0.02) / 0.05))
    w.user.position = np.array([0.1, 0.0])  # points behind the user get no rows
    assert len(block.rows(ctx).lo) == (pts[:, 0] >= 0.1).sum() > 0
    w.user.velocity = np.zeros(2)  # a standing user has no lane
    assert len(block.rows(ctx).lo) == 0


def test_vpfm_qp_with_the_user_lane_leaves_the_users_way_sideways_not_ahead_of_it():
    moves = {}
    for lane in (False, True):
        w = _lane_world()
        w.user.velocity = np.zeros(2)
        w.processes = [DynamicAttractors(w, AttractorConfig(), dynamic=False),
                       UserWalk(w, w.user_goal, 0.5)]
        cons = ["robots", "walls", "user", *(["user_lane"] if lane else []), "omega", "speed"]
        ctrl = make_controller("vpfm_qp", {"constraints": cons})
        ctrl.reset(w, np.random.default_rng(0))
        ep = simulate(w, ctrl, 0.05, 160, keep_trajectory=True)
        assert ep.record["collided_with"] is None
        moves[lane] = ep.trajectory[10, 0, :2] - ep.trajectory[0, 0, :2]
    assert moves[False][0] > 2 * abs(moves[False][1])  # herded: ahead of the user
    assert moves[True][1] > 0.2 and moves[True][1] > 2 * abs(moves[True][0])  # sideways


def _lane_points(w, look_ahead=2.0):
    from coord.controllers.qp.constraints.user_lane import lane_rows

    _robot, d, _e, p = lane_rows(w, look_ahead)
    return {tuple(np.round(q, 9)) for q in p}, d


def test_user_lane_stops_at_the_users_goal():
    # the lane 2 s ahead reaches x = -0.9 + 1.0 = 0.1: the corners and midpoints at x = -0.25
    # and 0; with the goal at x = -0.1 only the column x = -0.25 lies beside it
    w = _lane_world(user_at=(-0.9, 0.0))
    pts = w.control_world()
    full, _ = _lane_points(w)
    assert full == {tuple(np.round(q, 9)) for q in pts if q[0] <= 0.1}
    w.user_goal = np.array([-0.1, 0.0])
    short, _ = _lane_points(w)
    assert short == {tuple(np.round(q, 9)) for q in pts if q[0] <= -0.1} and short < full
    w.user_goal = None  # a world without a known goal: the whole look-ahead
    assert _lane_points(w)[0] == full


def test_user_lane_leaves_out_points_beyond_the_sensing_radius():
    # the piece 0.6 m beside the path: its points' lateral distances d = y - R are 0.125 (its
    # near edge), 0.35 and 0.575 m
    w = _lane_world(user_at=(-0.9, 0.0))
    w.poses[0, 1] = 0.6
    pts = w.control_world()
    beside = pts[pts[:, 0] <= 0.1]
    keep, d = _lane_points(w)
    assert keep == {tuple(np.round(q, 9)) for q in beside}
    assert np.allclose(np.sort(d), np.sort(beside[:, 1] - 0.25))
    w.sensing_radius[:] = 0.3
    keep, d = _lane_points(w)
    assert keep == {tuple(np.round(q, 9)) for q in beside if q[1] - 0.25 <= 0.3}
    assert len(keep) == 2 and np.allclose(d, 0.125)


def test_a_user_path_replaces_the_seeded_start_and_goal():
    """`user_path` (e.g. the paper's code's draws) fixes where the user starts and walks to,
    whatever the seed; without it the seed draws them; a path outside the room is refused."""
    fixed = scenarios.load(CLEAR, {"user_path": [[-3.75, 0.9], [3.75, -0.67]]})
    for seed in (0, 1):
        w = scenarios.build(fixed, np.random.default_rng(seed))
        assert w.user.position.tolist() == [-3.75, 0.9]
        assert w.user_goal.tolist() == [3.75, -0.67]
    drawn = [scenarios.build(scenarios.load(CLEAR, {}), np.random.default_rng(s)).user.position
             for s in (0, 1)]
    assert drawn[0].tolist() != drawn[1].tolist()
    with pytest.raises(CoordError, match="user_path: the user's path leaves the room"):
        scenarios.load(CLEAR, {"user_path": [[-4.4, 0.0], [3.75, 0.0]]})
