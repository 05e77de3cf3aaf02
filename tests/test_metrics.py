"""Tests for coord.sim.record and coord.analysis.metrics: per-episode records and Sec. IV-A aggregates."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import binomtest

from coord.analysis.metrics import aggregate, mean_std, wilson_interval
from coord.errors import CoordError
from coord.sim.record import RECORD_KEYS, episode_metrics


def _episode(outcome: str = "converged", **over: object) -> dict:
    kw = {"outcome": outcome, "steps": 200, "dt": 0.1,
              "converged_final": np.array([True, True, False, True]),
              "path_length": np.array([2.0, 3.0, 5.0, 0.3]),
              "straight_distance": np.array([1.0, 2.0, 4.0, 0.0]),
              "first_arrival_step": np.array([10, 49, 99, 0]),
              "controller_seconds": np.array([0.1, 0.2, 0.3]),
              "min_clearance": 0.05}
    kw.update(over)
    return episode_metrics(**kw)


def test_episode_converged_values() -> None:
    rec = _episode()
    assert set(rec) == set(RECORD_KEYS)
    assert rec["outcome"] == "converged"
    assert rec["robot_convergence"] == pytest.approx(0.75)
    assert rec["t_conv_s"] == pytest.approx(20.0)
    # robot 3 has zero straight distance and is excluded
    assert rec["dist_ratio"] == pytest.approx((2.0 + 1.5 + 1.25) / 3)
    assert rec["tpi_s"] == pytest.approx(0.2)
    assert rec["tpi_std_s"] == pytest.approx(0.1)
    assert rec["steps"] == 200
    assert rec["min_clearance_m"] == pytest.approx(0.05)
    assert rec["makespan_s"] == pytest.approx(10.0)  # (99 + 1) * 0.1
    json.dumps(rec, allow_nan=False)
    assert all(type(v) in (str, int, float, type(None)) for v in rec.values())


@pytest.mark.parametrize("outcome", ["collision", "deadlock"])
def test_episode_not_converged(outcome: str) -> None:
    rec = _episode(outcome, first_arrival_step=np.array([3, -1, 5, 0]))
    assert rec["t_conv_s"] is None and rec["dist_ratio"] is None
    assert rec["makespan_s"] is None
    assert rec["outcome"] == outcome


def test_episode_edge_cases() -> None:
    rec = _episode(controller_seconds=np.array([]), min_clearance=float("inf"),
                   straight_distance=np.zeros(4))
    assert rec["tpi_s"] is None and rec["tpi_std_s"] is None
    assert rec["min_clearance_m"] is None
    assert rec["dist_ratio"] is None
    assert _episode(controller_seconds=np.array([0.5]))["tpi_std_s"] == 0.0


def test_episode_bad_input() -> None:
    with pytest.raises(CoordError) as err:
        _episode("exploded")
    assert err.value.field == "outcome"
    with pytest.raises(ValueError):
        _episode(path_length=np.ones(3))


def test_wilson_hand_values() -> None:
    lo, hi = wilson_interval(0, 100)
    assert lo == 0.0 and hi == pytest.approx(0.0370, abs=5e-4)
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.404, abs=5e-4) and hi == pytest.approx(0.596, abs=5e-4)
    lo, hi = wilson_interval(100, 100)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.0370, abs=5e-4)
    with pytest.raises(ValueError):
        wilson_interval(1, 0)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_matches_scipy(kn: tuple[int, int]) -> None:
    k, n = kn
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ci.low, abs=1e-12)
    assert hi == pytest.approx(ci.high, abs=1e-12)


def test_mean_std() -> None:
    assert mean_std([]) is None
    assert mean_std([3.0]) == [3.0, 0.0]
    assert mean_std([1.0, 3.0]) == pytest.approx([2.0, np.sqrt(2.0)])


def test_aggregate() -> None:
    recs = [_episode(steps=s) for s in (100, 200, 300)]
    recs.append(_episode("collision", min_clearance=-0.01,
                         converged_final=np.array([True, False, False, False])))
    recs.append(_episode("deadlock", first_arrival_step=np.array([1, -1, 2, 3])))
    agg = aggregate(recs)
    assert agg["n"] == 5 and agg["n_converged"] == 3
    assert (agg["scr"], agg["coll"], agg["dead"]) == pytest.approx((0.6, 0.2, 0.2))
    assert (agg["scr_k"], agg["coll_k"], agg["dead_k"]) == (3, 1, 1)
    assert agg["scr_ci"] == pytest.approx(list(wilson_interval(3, 5)))
    assert agg["rcr"] == pytest.approx((0.75 * 4 + 0.25) / 5)
    assert agg["t_conv"] == pytest.approx([20.0, 10.0])  # 10, 20, 30 s; ddof=1
    assert agg["dist_ratio"][0] == pytest.approx(recs[0]["dist_ratio"])
    assert agg["dist_ratio"][1] == pytest.approx(0.0)
    assert agg["tpi"] == pytest.approx([0.2, 0.0])
    assert agg["min_clearance"] == pytest.approx(-0.01)
    assert agg["makespan"] == pytest.approx([10.0, 0.0])  # deadlock run undefined
    json.dumps(agg, allow_nan=False)


def test_aggregate_none_converged_and_empty() -> None:
    agg = aggregate([_episode("deadlock")])
    assert agg["scr"] == 0.0 and agg["t_conv"] is None and agg["dist_ratio"] is None
    assert agg["tpi"] == pytest.approx([0.2, 0.0])
    empty = aggregate([])
    assert empty["n"] == 0 and empty["scr"] is None and empty["scr_ci"] is None
    assert empty["tpi"] is None and empty["min_clearance"] is None
    with pytest.raises(CoordError):
        aggregate([{"outcome": "bogus"}])
