"""By-value tests of code that earlier tests left unpinned: a disturbance's pull, its end and
its record; the attractors' bookkeeping; the assistive record (the user's start, a collision
with the user, the clearance against shapely); limit interventions that happen; CBF-MPC's
warm-start shift."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from coord.controllers import Command
from coord.controllers.cbf_mpc.layout import Layout
from coord.sim import scenarios
from coord.sim.attractors import AttractorConfig, DynamicAttractors, State
from coord.sim.disturbances import Disturbances, Event
from coord.sim.geometry import rectangle
from coord.sim.loop import simulate
from coord.sim.world import UserDisc, World

ROOT = Path(__file__).resolve().parents[1]
CLEAR = ROOT / "scenarios" / "clear_way.toml"


def _world(poses, targets, v_max=0.6) -> World:
    poses, targets = np.asarray(poses, float), np.asarray(targets, float)
    n = len(poses)
    return World(polygons=[rectangle(0.5, 0.45)] * n, poses=poses, targets=targets,
                 v_max=np.full(n, v_max), omega_max=np.full(n, 2.0),
                 sensing_radius=np.full(n, 2.0), buffer=np.full(n, 0.15), dt=0.1)


class _Constant:
    """Commands the same body velocities every step."""

    def __init__(self, velocities) -> None:
        self.v = np.asarray(velocities, float)

    def reset(self, world, rng) -> None:
        pass

    def command(self, world, t) -> Command:
        return Command(self.v.copy())


# ------------------------------------------------------------------ disturbances

def test_a_pull_heads_for_the_centre_as_it_starts_and_keeps_that_direction():
    w = _world([[1.0, 1.0, 0.0]], [[5.0, 0.0, 0.0]])
    d = Disturbances([Event("pull", 0, 0.0, 1.0, 0.2, 0.0)], centre=np.array([4.0, 5.0]))
    ext, hold = d.disturbance(w, 0.0)
    assert hold is None
    assert ext[0] == pytest.approx([0.2 * 0.6, 0.2 * 0.8, 0.0])  # towards (4, 5): (3, 4)/5
    w.poses[0, :2] = [4.0, 0.0]  # the piece moved: the pull keeps its first direction
    assert d.disturbance(w, 0.5)[0][0] == pytest.approx([0.12, 0.16, 0.0])


def test_an_event_is_active_on_its_half_open_interval_only():
    w = _world([[0.0, 0.0, 0.0]], [[5.0, 0.0, 0.0]])
    d = Disturbances([Event("push", 0, 1.0, 0.5, 0.3, np.pi)])
    active = [d.disturbance(w, t)[0] is not None for t in (0.9, 1.0, 1.4, 1.5, 1.6)]
    assert active == [False, True, True, False, False]
    assert d.disturbance(w, 1.2)[0][0] == pytest.approx([-0.3, 0.0, 0.0])


def test_recovery_is_the_time_from_the_events_end_to_the_piece_back_in_tolerance():
    w = _world([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]], [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    d = Disturbances([Event("stop", 1, 0.5, 0.5, 0.0, 0.0), Event("push", 0, 0.2, 1.0, 0.1, 0.0)])
    for t in (0.5, 1.0, 1.1):  # piece 0 stays off its target until t = 1.7
        w.poses[0, 0] = 1.0
        d.after_step(w, t)
    w.poses[0, 0] = 0.0
    d.after_step(w, 1.7)
    assert not d.done(w) or d.now >= d.end
    rec = d.record()["disturbances"]
    assert [list(e) for e in rec] == [["kind", "piece", "t", "duration", "recovery_s"]] * 2
    assert [e["kind"] for e in rec] == ["stop", "push"]
    assert rec[0]["recovery_s"] == pytest.approx(0.0)  # piece 1 never left: 0 s at its end
    assert rec[1]["recovery_s"] == pytest.approx(1.7 - 1.2)
    assert d.done(w)


# ------------------------------------------------------------------ attractors

def test_attractors_are_done_only_when_every_piece_is_parked_and_track_the_displacement():
    w = _world([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]], [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    att = DynamicAttractors(w, AttractorConfig())
    assert att.done(w)
    att.state[1] = State.AVOIDING
    assert not att.done(w)
    w.poses[1, :2] = [2.3, 0.4]
    att.after_step(w, 0.1)
    w.poses[1, :2] = [2.1, 0.0]
    att.after_step(w, 0.2)
    assert att.record() == {"displacement_max_m": pytest.approx(0.5)}
    att.state[1] = State.PARKED
    assert att.done(w)


# ------------------------------------------------------------------ the assistive record

@pytest.mark.parametrize("side, pick", [("left", min), ("right", max)])
def test_the_user_starts_on_the_side_asked_for(side, pick):
    sc = scenarios.load(CLEAR, {"user_side": side})
    for seed in range(3):
        w = scenarios.build(sc, np.random.default_rng(seed))
        assert w.user.position[0] == pick(sc.user_x)
        assert sc.user_y[0] <= w.user.position[1] <= sc.user_y[1]


def test_a_collision_with_the_user_is_recorded_as_such():
    w = _world([[0.0, 0.0, 0.0]], [[3.0, 0.0, 0.0]])
    w.user = UserDisc(position=np.array([1.2, 0.0]), velocity=np.zeros(2), radius=0.3)
    rec = simulate(w, _Constant([[0.5, 0.0, 0.0]]), 0.1, 100).record
    assert rec["outcome"] == "collision" and rec["collided_with"] == "user"
    assert rec["user_clearance_min_m"] == 0.0


def test_the_user_clearance_is_the_smallest_distance_over_the_run_by_shapely():
    w = _world([[0.0, 0.0, 0.0]], [[0.0, 3.0, 0.0]])
    w.user = UserDisc(position=np.array([1.5, 1.0]), velocity=np.zeros(2), radius=0.3)
    ep = simulate(w, _Constant([[0.0, 0.4, 0.0]]), 0.1, 30, keep_trajectory=True)
    user = shapely.Point(1.5, 1.0).buffer(0.3, 256)
    dist = [w.polygons[0].to_shapely(p[0]).distance(user) for p in ep.trajectory]
    assert ep.record["outcome"] == "deadlock"
    assert ep.record["user_clearance_min_m"] == pytest.approx(min(dist), abs=2e-4)
    assert min(dist) < dist[0] - 0.1  # the closest point was passed, not the start


# ------------------------------------------------------------------ limits

def test_limit_interventions_count_the_robot_steps_the_limits_changed():
    w = _world([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0]], [[9.0, 0.0, 0.0], [9.0, 3.0, 0.0]],
               v_max=0.5)
    rec = simulate(w, _Constant([[1.0, 0.0, 0.0], [0.25, 0.0, 0.0]]), 0.1, 10).record
    assert rec["limit_interventions"] == pytest.approx(0.5)  # robot 0 every step, robot 1 never
    assert rec["max_limit_excess"] == pytest.approx(0.5)     # |0.5 - 1.0| / 1.0


# ------------------------------------------------------------------ CBF-MPC's shift

def test_the_warm_start_shift_moves_every_block_one_stage_and_repeats_the_last():
    lay = Layout(None)
    sym = SimpleNamespace(numel=lambda: 2)
    for k in range(3):
        lay.var(("u", 0, k), sym)
    lay.var(("x", 0, 0), SimpleNamespace(numel=lambda: 3))
    lay.var(("x", 0, 1), SimpleNamespace(numel=lambda: 1))  # another size: not its successor
    for k in range(2):
        lay.var(("lam", 0, 1, k), sym)
    shift = lay.shift("z")
    z = np.arange(lay.nz) * 10.0
    new = z[shift]
    u, lam = lay.stack("u"), lay.stack("lam")
    assert np.array_equal(new[u[0]], z[u[1]]) and np.array_equal(new[u[1]], z[u[2]])
    assert np.array_equal(new[u[2]], z[u[2]])  # the last stage repeats
    for key in (("x", 0, 0), ("x", 0, 1)):  # no successor of its size: left as it is
        assert np.array_equal(new[lay.z[key]], z[lay.z[key]])
    assert np.array_equal(new[lam[0]], z[lam[1]]) and np.array_equal(new[lam[1]], z[lam[1]])
