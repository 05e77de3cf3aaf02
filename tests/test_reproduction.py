"""Slow reproduction checks of the paper's tables (run with `pytest -m slow`)."""

from __future__ import annotations

import pytest

from coord.analysis.metrics import aggregate
from coord.experiments.store.results import ResultStore
from coord.experiments.sweep import sweep

pytestmark = pytest.mark.slow


def _agg(store: ResultStore, experiment: str, method: str, radius: float) -> dict:
    rows = [r["record"] for r in store.records(experiment, method)
            if abs(r["params"]["radius"] - radius) < 1e-9]
    assert len(rows) == 100
    return aggregate(rows)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    with ResultStore(tmp_path_factory.mktemp("repro") / "r.db") as s:
        for exp in ("scenarios/paper/table1.toml", "scenarios/paper/table2.toml"):
            sweep(exp, s, jobs_n=2, progress=False)
        yield s


def test_table1_vpfm(store):
    assert _agg(store, "table1", "vpfm", 0.1)["scr"] >= 0.98
    a = _agg(store, "table1", "vpfm", 0.9)
    assert a["scr"] >= 0.95 and a["coll"] <= 0.02


def test_table2_vpfm(store):
    assert _agg(store, "table2", "vpfm", 0.1)["rcr"] == 1.0
    a = _agg(store, "table2", "vpfm", 0.4)
    assert a["rcr"] >= 0.93 and a["coll"] <= 0.03
