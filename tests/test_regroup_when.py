"""`regroup_when`: where the dynamic attractors' far / behind release is tested, on hand-built
user tracks (the user walks +x along y = 0 at 0.5 m/s)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coord.cli import main
from coord.sim import scenarios
from coord.sim.attractors import AttractorConfig, DynamicAttractors, State
from coord.sim.geometry import rectangle
from coord.sim.world import UserDisc, World

DT = 0.05
ROOT = Path(__file__).resolve().parents[1]
ROOM = ROOT / "scenarios" / "room_clear_way.toml"


def _att(rule: str) -> DynamicAttractors:
    parking = np.array([[0.0, 0.3, 0.0]])
    world = World(polygons=[rectangle(0.5, 0.4)], poses=parking.copy(), targets=parking.copy(),
                  v_max=np.full(1, 0.3), omega_max=np.full(1, 2.0),
                  sensing_radius=np.full(1, 2.0), buffer=np.full(1, 0.15))
    return DynamicAttractors(world, AttractorConfig(regroup_when=rule))


def _step(att, goals, ux, piece, vx=0.5):
    return att.update(goals, np.array([ux, 0.0]), np.array([vx, 0.0]), 0.25, DT, None,
                      np.array([piece], float))


def _aside(att) -> np.ndarray:
    """The user approaching from x = -1: the goal moves aside (+y), the piece at its parking."""
    goals = _step(att, att.parking[:, :2], -1.0, (0.0, 0.3))
    assert att.state[0] == State.AVOIDING and goals[0, 1] > 0.3
    return goals


def test_a_goal_behind_the_user_stays_aside_while_its_piece_is_still_ahead():
    # the user at x = 0.5 has passed the goal (cos(v, g - u) < -0.15), the piece pushed to
    # (1.0, 0.1) is 0.26 m from the user's disc, ahead of it (Gamma_u ~ 1.0, cos ~ 0.98)
    out = {}
    for rule in ("goal", "piece"):
        att = _att(rule)
        aside = _aside(att)
        out[rule] = (_step(att, aside.copy(), 0.5, (1.0, 0.1)), att.state[0], aside)
    goals, state, aside = out["goal"]
    assert state == State.PARKED and np.allclose(goals, [[0.0, 0.3]])  # back behind the user
    goals, state, aside = out["piece"]
    assert state != State.PARKED and np.allclose(goals, aside)  # kept aside, not moved on
    assert goals[0, 1] > 0.3 + 1e-6


def test_the_goal_returns_once_the_piece_is_behind_or_far_too():
    for piece in ((0.0, 0.6), (1.0, -1.6)):  # behind the user at x = 0.5; far ahead (Gamma > 2)
        att = _att("piece")
        goals = _step(att, _aside(att), 0.5, piece)
        assert att.state[0] == State.PARKED and np.allclose(goals, [[0.0, 0.3]]), piece


def test_a_far_goal_with_its_piece_near_and_ahead_is_not_released():
    # the user at x = -3 (the goal's Gamma_u > 2), the piece 0.55 m ahead of the user's disc
    states = {}
    for rule in ("goal", "piece"):
        att = _att(rule)
        goals = _step(att, att.parking[:, :2], -3.0, (-2.2, 0.0))
        states[rule] = att.state[0]
        assert (goals[0, 1] > 0.3) == (rule == "piece")
    assert states == {"goal": State.PARKED, "piece": State.AVOIDING}


def test_a_slow_user_parks_the_goal_under_either_rule():
    for rule in ("goal", "piece"):
        att = _att(rule)
        goals = _step(att, _aside(att), -0.9, (0.4, 0.1), vx=0.1)
        assert att.state[0] == State.PARKED and np.allclose(goals, [[0.0, 0.3]])


def test_before_command_tests_the_world_pose_of_the_piece():
    for rule, parked in (("goal", True), ("piece", False)):
        att = _att(rule)
        aside = _aside(att)
        w = World(polygons=[rectangle(0.5, 0.4)], poses=np.array([[1.0, 0.1, 0.0]]),
                  targets=np.array([[aside[0, 0], aside[0, 1], 0.0]]), v_max=np.full(1, 0.3),
                  omega_max=np.full(1, 2.0), sensing_radius=np.full(1, 2.0),
                  buffer=np.full(1, 0.15))
        w.dt = DT
        w.user = UserDisc(0.25, np.array([0.5, 0.0]), np.array([0.5, 0.0]))
        att.before_command(w, 0.0)
        assert (att.state[0] == State.PARKED) == parked


def test_the_scenario_key_reaches_the_attractors():
    assert scenarios.load(ROOM).attractor_config().regroup_when == "goal"
    sc = scenarios.load(ROOM, {"regroup_when": "piece"})
    assert sc.attractor_config().regroup_when == "piece"


def test_an_unknown_value_is_refused():
    with pytest.raises(ValueError, match="regroup_when"):
        AttractorConfig(regroup_when="nearest")


def test_the_cli_refuses_an_unknown_value_in_one_line(capsys):
    assert main(["run", str(ROOM), "--method", "vpfm", "--seed", "0",
                 "--set", "regroup_when=around"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(ROOM) in err and ": regroup_when: " in err and "around" in err, err
