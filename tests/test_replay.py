"""`coord` behaves as before on the same inputs: stored episodes of results/results.db run again.

What reproducibility means here (`coord.experiments.provenance`): on one machine class an episode
runs again to the same record, bit for bit; across classes (another SIMD level or BLAS kernel)
the chaotic closed loop lets single episodes drift apart, while the statistics of many runs
agree. So each stored episode is compared exactly with a record of this machine's class (its
own stored row if that names the class, else `tests/data/replay_records.json`, which
`python tests/replay_cases.py` extends), and on any machine the outcomes and metrics of the
stored runs of three configurations are compared as samples.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from replay_cases import CASES, REFERENCE, ROOT, comparable, replay, stored_rows
from scipy import stats

from coord.experiments.provenance import platform_info
from coord.experiments.store.results import ResultStore

STAT_CASES = CASES[:3]  # cheap configurations (about 0.3 s an episode)
STAT_RUNS = 20
P_MIN = 1e-3  # a paired test below this fails: the code's statistics moved


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    db = tmp_path_factory.mktemp("replay") / "results.db"
    shutil.copy(ROOT / "results" / "results.db", db)  # read-only use of the committed store
    with ResultStore(db) as st:
        yield st


def _reference(row: dict) -> dict | None:
    """This machine class's record of the stored episode `row`, or None."""
    mine = platform_info()["class"]
    if row["record"].get("platform", {}).get("class") == mine:
        return row["record"]
    known = json.loads(REFERENCE.read_text()) if REFERENCE.is_file() else {}
    return known.get(mine, {}).get("records", {}).get(row["key"])


def _assert_same(record: dict, expected: dict) -> None:
    record, expected = comparable(record), comparable(expected)
    assert set(expected) <= set(record)  # fields added later are fine
    for key, value in expected.items():
        if isinstance(value, float):
            assert record[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        else:
            assert record[key] == value, key


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]}-{c[3]}")
def test_a_stored_episode_runs_again_to_its_machine_class_record(store, case):
    row = stored_rows(store, case)[0]
    expected = _reference(row)
    if expected is None:
        pytest.skip(f"no record of machine class {platform_info()['class']} for this episode "
                    "(python tests/replay_cases.py adds one); the sample test still runs")
    _assert_same(replay(case, row["seed"]), expected)


def test_every_replay_case_has_a_reference_of_some_class(store):
    """The reference file covers the cases (a case added without one fails here)."""
    known = json.loads(REFERENCE.read_text())
    keys = {stored_rows(store, case)[0]["key"] for case in CASES}
    assert any(keys <= set(entry["records"]) for entry in known.values())


def _assert_statistics_hold(store, case: tuple, runs: int) -> None:
    """The first `runs` stored runs of a configuration, run again on whatever machine this
    is: the same outcome in at least 90 % of them, and no systematic shift of their
    convergence times, distance ratios and clearances (Wilcoxon's signed-rank test on the
    paired differences)."""
    rows = stored_rows(store, case)[:runs]
    assert len(rows) == runs
    again = [replay(case, r["seed"]) for r in rows]
    same = sum(a["outcome"] == r["record"]["outcome"] for a, r in zip(again, rows))
    assert same >= 0.9 * runs, f"{same} of {runs} outcomes as stored"
    for field in ("t_conv_s", "dist_ratio", "min_clearance_m"):
        pairs = [(a[field], r["record"][field]) for a, r in zip(again, rows)
                 if a.get(field) is not None and r["record"].get(field) is not None]
        diff = np.array([x - y for x, y in pairs])
        if np.count_nonzero(np.abs(diff) > 1e-12) < 5:  # (nearly) all replayed exactly
            continue
        assert stats.wilcoxon(diff).pvalue >= P_MIN, (field, diff)


@pytest.mark.parametrize("case", STAT_CASES, ids=lambda c: f"{c[0]}-{c[1]}-{c[3]}")
def test_stored_statistics_hold_on_any_machine(store, case):
    _assert_statistics_hold(store, case, STAT_RUNS)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES[:4], ids=lambda c: f"{c[0]}-{c[1]}-{c[3]}")
def test_stored_statistics_hold_over_100_runs(store, case):
    _assert_statistics_hold(store, case, 100)
