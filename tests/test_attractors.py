"""The dynamic attractor state machine on hand-built user tracks, and the user's walk."""

from __future__ import annotations

import numpy as np
import pytest

from coord.sim.attractors import AttractorConfig, DynamicAttractors, State, UserWalk
from coord.sim.geometry import rectangle
from coord.sim.world import UserDisc, World

DT = 0.05


def _world(parking=((0.0, 0.3, 0.0),)) -> World:
    parking = np.array(parking, float)
    n = len(parking)
    return World(polygons=[rectangle(0.5, 0.4)] * n, poses=parking.copy(),
                 targets=parking.copy(), v_max=np.full(n, 0.6), omega_max=np.full(n, 2.0),
                 sensing_radius=np.full(n, 2.0), buffer=np.full(n, 0.15))


def _step(att, goals, ux, uy, vx=0.5, vy=0.0, workspace=None):
    return att.update(goals, np.array([ux, uy]), np.array([vx, vy]), 0.25, DT, workspace)


def test_far_user_keeps_the_goal_parked():
    att = DynamicAttractors(_world(), AttractorConfig())
    goals = _step(att, att.parking[:, :2], -3.0, 0.0)
    assert att.state[0] == State.PARKED and np.allclose(goals, [[0.0, 0.3]])


def test_approaching_user_on_a_close_path_moves_the_goal_aside_then_holds_then_parks():
    att = DynamicAttractors(_world(), AttractorConfig())
    goals = att.parking[:, :2].copy()
    states, ys = [], []
    for x in np.arange(-3.0, 3.0, 0.5 * DT):  # the user walks +x along y = 0
        goals = _step(att, goals, x, 0.0)
        states.append(int(att.state[0]))
        ys.append(goals[0, 1])
    states = np.array(states)
    first_avoid = np.argmax(states == State.AVOIDING)
    assert states[0] == State.PARKED and first_avoid > 0
    assert np.all(np.diff(ys[:first_avoid + 1]) >= 0)  # moved away from the path: +y only
    assert max(ys) - 0.3 > 0.2  # moved aside by a clear margin
    hold = np.flatnonzero(states == State.HOLDING)
    assert len(hold) and hold[0] > first_avoid  # enough gap: holds still
    assert np.allclose(np.diff(np.array(ys)[hold[:5]]), 0.0)
    assert states[-1] == State.PARKED and ys[-1] == pytest.approx(0.3)  # past: back home
    # the gap is the criterion: at the first HOLDING step the sideways clearance suffices
    assert ys[hold[0]] >= 0.25 + 0.25 + 0.15 - 1e-9


def test_the_goal_moves_to_the_side_it_is_on_and_keeps_that_side():
    att = DynamicAttractors(_world(((0.0, -0.1, 0.0),)), AttractorConfig())
    goals = _step(att, att.parking[:, :2], -1.0, 0.0)
    assert att.state[0] == State.AVOIDING and goals[0, 1] < -0.1  # below the path: down
    goals = _step(att, goals, -0.9, -0.4)  # the user veers below the goal: side is kept
    assert att.state[0] == State.AVOIDING and goals[0, 1] < -0.1 - 1e-6


def test_stopped_or_departing_user_parks_the_goal():
    att = DynamicAttractors(_world(), AttractorConfig())
    goals = _step(att, att.parking[:, :2], -1.0, 0.0)
    assert att.state[0] == State.AVOIDING
    moved = goals.copy()
    assert _step(att, moved, -1.0, 0.0, vx=0.1) == pytest.approx(att.parking[:, :2])  # slow
    assert att.state[0] == State.PARKED
    goals = _step(att, att.parking[:, :2], -1.0, 0.0)
    assert att.state[0] == State.AVOIDING
    goals = _step(att, goals, -1.0, 0.0, vx=-0.5)  # heading away
    assert att.state[0] == State.PARKED and np.allclose(goals, att.parking[:, :2])


def test_thresholds_are_config_keys():
    cfg = AttractorConfig(regroup_gamma=1.2)  # needs the user much closer to react
    att = DynamicAttractors(_world(), cfg)
    _step(att, att.parking[:, :2], -1.0, 0.0)
    assert att.state[0] == State.PARKED
    att = DynamicAttractors(_world(), AttractorConfig(margin=0.0))
    _step(att, att.parking[:, :2], -1.0, 0.55)  # gap 0.25 - 0.5 < 0 without margin too
    assert att.state[0] == State.AVOIDING
    att = DynamicAttractors(_world(), AttractorConfig(margin=0.0))
    _step(att, att.parking[:, :2], -1.0, 0.85)  # gap 0.55 - 0.5 >= 0: holds (parked pose)
    assert att.state[0] == State.HOLDING


def test_goals_stay_inside_the_workspace():
    att = DynamicAttractors(_world(((0.0, 1.2, 0.0),)), AttractorConfig(gain=1000.0))
    goals = _step(att, att.parking[:, :2], -0.8, 1.0, workspace=(-5.0, 5.0, -2.0, 2.0))
    inset = rectangle(0.5, 0.4).circumradius + 0.15
    assert goals[0, 1] == pytest.approx(2.0 - inset)


def test_before_command_moves_world_targets_only_when_dynamic():
    for dynamic in (False, True):
        w = _world()
        w.dt = DT
        w.user = UserDisc(0.25, np.array([-1.0, 0.0]), np.array([0.5, 0.0]))
        att = DynamicAttractors(w, AttractorConfig(), dynamic=dynamic)
        att.before_command(w, 0.0)
        assert (w.targets[0, 1] > 0.3) == dynamic


def test_user_walks_at_its_speed_and_stops_at_its_goal():
    w = _world()
    w.dt = 0.1
    w.user = UserDisc(0.25, np.array([0.0, 0.0]), np.zeros(2))
    walk = UserWalk(w, np.array([1.0, 0.0]), 0.5)
    assert np.allclose(w.user.velocity, [0.5, 0.0]) and not walk.done(w)
    for k in range(19):
        walk.after_step(w, 0.1 * (k + 1))
    assert w.user.position[0] == pytest.approx(0.95) and not walk.done(w)
    walk.after_step(w, 2.0)
    walk.after_step(w, 2.1)
    assert np.allclose(w.user.position, [1.0, 0.0]) and walk.done(w)
    assert np.allclose(w.user.velocity, 0.0)


ROOM = (-2.0, 2.0, -1.5, 1.5)


def test_room_rule_sends_a_goal_without_room_on_its_side_to_the_other_side():
    # the goal 0.05 m below the user's path and 0.55 m above the inset bottom wall: below it
    # the gap can reach 0.05 + 0.05 < 0.25 + 0.25 + 0.15; above there is room
    inset = rectangle(0.5, 0.4).circumradius + 0.15
    y = -1.5 + inset + 0.05
    for rule, down in (("offset", True), ("room", False)):
        att = DynamicAttractors(_world(((0.0, y, 0.0),)), AttractorConfig(side_rule=rule))
        goals = _step(att, att.parking[:, :2], -1.0, y + 0.05, workspace=ROOM)
        assert att.state[0] == State.AVOIDING
        assert (goals[0, 1] < y) == down and (goals[0, 1] > y) == (not down)


def test_room_rule_keeps_the_side_the_goal_is_on_when_both_or_neither_have_room():
    att = DynamicAttractors(_world(((0.0, -0.1, 0.0),)), AttractorConfig(side_rule="room"))
    goals = _step(att, att.parking[:, :2], -1.0, 0.0, workspace=ROOM)
    assert att.state[0] == State.AVOIDING and goals[0, 1] < -0.1  # room on both sides: down
    narrow = (-2.0, 2.0, -0.9, 0.9)  # neither side has room for the gap
    att = DynamicAttractors(_world(((0.0, -0.1, 0.0),)), AttractorConfig(side_rule="room"))
    goals = _step(att, att.parking[:, :2], -1.0, 0.0, workspace=narrow)
    assert goals[0, 1] < -0.1


def test_room_rule_stops_the_goal_at_the_inset_wall_instead_of_sliding_along_it():
    inset = rectangle(0.5, 0.4).circumradius + 0.15
    narrow = (-3.0, 3.0, -1.0, 0.8)  # neither side has room for the gap: the goal goes down
    xs, ys, states = {}, {}, {}
    for rule in ("offset", "room"):
        att = DynamicAttractors(_world(((0.0, -0.3, 0.0),)),
                                AttractorConfig(side_rule=rule, gain=100.0))
        goals = att.parking[:, :2].copy()
        xs[rule], ys[rule], states[rule] = [], [], []
        for k in range(40):  # a slanted path just above the goal, heading +x and a bit up
            goals = _step(att, goals, -1.0 + 0.025 * k, -0.25 + 0.0025 * k, vx=0.5, vy=0.05,
                          workspace=narrow)
            xs[rule].append(goals[0, 0])
            ys[rule].append(goals[0, 1])
            states[rule].append(int(att.state[0]))
    assert ys["offset"][0] == pytest.approx(-1.0 + inset)  # clamped at the inset wall
    assert max(xs["offset"]) > 0.5  # ... and sliding ahead with the user
    assert all(s == State.AVOIDING for s in states["room"])
    assert np.allclose(ys["room"], -1.0 + inset)  # stopped where its ray meets the wall
    assert np.ptp(xs["room"]) < 1e-12  # and stays put there
    assert abs(xs["room"][0]) < 0.05  # its ray is perpendicular to the path


def test_unknown_side_rule_is_refused():
    with pytest.raises(ValueError, match="side_rule"):
        AttractorConfig(side_rule="nearest")


def test_the_margin_widens_the_sideways_gap_a_goal_needs():
    # user path 0.55 m beside the goal: 0.55 - (0.25 + 0.25) = 0.05 m to spare without margin
    states = {}
    for margin in (0.0, 0.04, 0.06, 0.15):
        att = DynamicAttractors(_world(), AttractorConfig(margin=margin))
        _step(att, att.parking[:, :2], -1.0, 0.85)
        states[margin] = att.state[0]
    assert states == {0.0: State.HOLDING, 0.04: State.HOLDING, 0.06: State.AVOIDING,
                      0.15: State.AVOIDING}
    # the goal moves aside until the gap with the margin is reached, then holds
    att = DynamicAttractors(_world(), AttractorConfig(margin=0.3))
    goals = att.parking[:, :2].copy()
    for x in np.arange(-1.2, -0.6, 0.5 * DT):
        goals = _step(att, goals, x, 0.0)
        if att.state[0] == State.HOLDING:
            break
    assert att.state[0] == State.HOLDING and goals[0, 1] >= 0.25 + 0.25 + 0.3 - 1e-9


def test_the_room_rule_counts_the_margin_in_the_room_a_side_needs():
    # the goal 0.05 m below the path, 0.5 m above the inset bottom wall: 0.55 m of room below,
    # enough for 0.25 + 0.25 without margin, not with the default 0.15
    inset = rectangle(0.5, 0.4).circumradius + 0.15
    y = -1.5 + inset + 0.5
    for margin, down in ((0.0, True), (0.15, False)):
        att = DynamicAttractors(_world(((0.0, y, 0.0),)),
                                AttractorConfig(side_rule="room", margin=margin))
        goals = _step(att, att.parking[:, :2], -1.0, y + 0.05, workspace=ROOM)
        assert att.state[0] == State.AVOIDING
        assert (goals[0, 1] < y) == down
