"""Tests for coord.experiments.store.results: round trip, resume, crash safety, schema checks."""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from coord.errors import CoordError
from coord.experiments.store.results import ResultStore
from coord.experiments.store.rows import canonical_params, git_revision, package_versions

ROOT = Path(__file__).resolve().parents[1]


def put(store: ResultStore, experiment: str, method: str, params: dict, run: int, seed: int,
        record: dict, table: str | None = None) -> bool:
    """Store a row keyed by its identity (what a sweep keys by content)."""
    key = f"{experiment}|{method}|{canonical_params(params)}|{run}"
    return store.put(experiment, table or experiment, key, method, params,
                     {"method": method, "scenario": params, "config": {}}, run, seed, record)


def done_keys(store: ResultStore, experiment: str) -> set:
    return {(r["method"], canonical_params(r["params"]), r["run"])
            for r in store.records(experiment)}


def _record(run: int) -> dict:
    return {"outcome": "converged" if run % 2 == 0 else "deadlock", "robot_convergence": 0.5,
            "t_conv_s": 12.5 if run % 2 == 0 else None, "dist_ratio": 1.2, "tpi_s": 0.01,
            "tpi_std_s": 0.001, "steps": 125 + run, "min_clearance_m": 0.02,
            "makespan_s": None}


def test_canonical_params() -> None:
    assert canonical_params({"b": 1, "a": [1, 2]}) == '{"a":[1,2],"b":1}'
    assert canonical_params({"r": np.float64(0.1), "n": np.int64(3)}) == '{"n":3,"r":0.1}'
    with pytest.raises(CoordError):
        canonical_params({"x": object()})
    with pytest.raises(CoordError):
        canonical_params([1, 2])  # type: ignore[arg-type]


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "dir" / "res.db"
    params = {"radius": 0.1, "n": 10}
    with ResultStore(path) as store:
        assert put(store, "exp1", "vpfm", params, 0, 42, _record(0)) is True
        put(store, "exp1", "dsm", params, 0, 42, _record(1))
        rec3 = {**_record(3), "steps": np.int64(128), "tpi_s": np.float32(0.5)}
        put(store, "exp2", "vpfm", {"radius": 0.9}, 3, 7, rec3)
        assert store.experiments() == ["exp1", "exp2"]
        rows = store.records("exp1", "vpfm")
        assert len(rows) == 1 and len(store.records()) == 3
        assert len(store.records(method="vpfm")) == 2
        row = rows[0]
        assert row["params"] == params and row["record"] == _record(0)
        assert (row["experiment"], row["method"], row["run"], row["seed"]) == ("exp1", "vpfm",
                                                                               0, 42)
        assert row["outcome"] == "converged" and row["t_conv_s"] == 12.5
        assert row["steps"] == 125 and row["min_clearance_m"] == 0.02
        assert row["versions"] == package_versions()
        assert set(row["versions"]) == {"python", "numpy", "scipy", "shapely", "python-fcl",
                                        "coord"}
        assert row["git_rev"] == store.git_rev
        assert row["created_at"]
        row3 = store.records("exp2")[0]
        assert row3["t_conv_s"] is None and row3["steps"] == 128 and row3["tpi_s"] == 0.5
        assert row3["record"]["steps"] == 128
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


def test_git_revision(tmp_path: Path) -> None:
    rev = git_revision()
    assert rev is None or (len(rev.removesuffix("+dirty")) == 40
                           and all(c in "0123456789abcdef" for c in rev.removesuffix("+dirty")))
    assert git_revision(tmp_path) is None
    assert git_revision(tmp_path / "does-not-exist") is None


def test_git_revision_marks_uncommitted_code(tmp_path: Path) -> None:
    import shutil

    if shutil.which("git") is None:
        pytest.skip("git is not installed")

    def git(*args: str) -> None:
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
                       cwd=tmp_path, check=True, capture_output=True)

    (tmp_path / "coord").mkdir()
    (tmp_path / "coord" / "a.py").write_text("x = 1\n")
    (tmp_path / "results.txt").write_text("1\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-qm", "c")
    clean = git_revision(tmp_path / "coord")
    assert clean is not None and len(clean) == 40
    (tmp_path / "results.txt").write_text("2\n")  # results are not code
    assert git_revision(tmp_path / "coord") == clean
    (tmp_path / "coord" / "a.py").write_text("x = 2\n")
    assert git_revision(tmp_path / "coord") == clean + "+dirty"


def test_resume_semantics(tmp_path: Path) -> None:
    path = tmp_path / "res.db"
    keys = [("vpfm" if i % 2 else "dsm", {"radius": 0.1 * (i % 3)}, i) for i in range(10)]
    with ResultStore(path) as store:
        for method, params, run in keys[:5]:
            put(store, "e", method, params, run, run, _record(run))
    with ResultStore(path) as store:
        done = done_keys(store, "e")
        assert done == {(m, canonical_params(p), r) for m, p, r in keys[:5]}
        assert done_keys(store, "other") == set()
        for method, params, run in keys:
            if (method, canonical_params(params), run) not in done:
                assert put(store, "e", method, params, run, run, _record(run))
        # putting an existing key again is ignored and keeps the first row
        assert put(store, "e", *keys[0][:3], 999, {"outcome": "collision"}) is False
        rows = store.records("e")
        assert len(rows) == 10
        assert len({(r["method"], json.dumps(r["params"]), r["run"]) for r in rows}) == 10
        first = next(r for r in rows if r["run"] == keys[0][2])
        assert first["seed"] == keys[0][2] and first["record"] == _record(keys[0][2])


WRITER = textwrap.dedent("""
    import sys, time
    from coord.experiments.store.results import ResultStore
    store = ResultStore(sys.argv[1])
    for run in range(int(sys.argv[2])):
        store.put("crash", "crash", 'crash|vpfm|{"radius":0.1}|' + str(run), "vpfm",
                  {"radius": 0.1}, {}, run, run,
              {"outcome": "deadlock", "steps": run, "pad": "x" * 2000})
        print(run, flush=True)
        time.sleep(0.002)
""")


def test_killed_writer(tmp_path: Path) -> None:
    path, total = tmp_path / "crash.db", 1000
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(total)], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    try:
        for _ in range(30):  # wait until at least 30 rows are committed
            assert proc.stdout is not None and proc.stdout.readline()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        assert proc.stdout is not None
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    key = canonical_params({"radius": 0.1})
    with ResultStore(path) as store:
        rows = store.records("crash")
        done = done_keys(store, "crash")
        assert 30 <= len(rows) < total and len(done) == len(rows)
        for row in rows:  # every stored row is complete
            assert row["record"] == {"outcome": "deadlock", "steps": row["run"], "pad": "x" * 2000}
            assert row["seed"] == row["run"] and row["created_at"]
        for run in range(total):
            if ("vpfm", key, run) not in done:
                put(store, "crash", "vpfm", {"radius": 0.1}, run, run, {"outcome": "deadlock", "steps": run})
    with ResultStore(path) as store:
        assert done_keys(store, "crash") == {("vpfm", key, run) for run in range(total)}
        assert sorted(r["run"] for r in store.records("crash")) == list(range(total))


def test_schema_mismatch(tmp_path: Path) -> None:
    path = tmp_path / "old.db"
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE episodes (experiment TEXT, method TEXT, run INTEGER)")
    con.commit()
    con.close()
    with pytest.raises(CoordError) as err:
        ResultStore(path)
    assert err.value.file == str(path) and "schema" in err.value.problem


def test_not_sqlite(tmp_path: Path) -> None:
    path = tmp_path / "notes.db"
    path.write_text("this is not a database, just some text\n" * 50)
    with pytest.raises(CoordError) as err:
        ResultStore(path)
    assert err.value.file == str(path)


def test_bad_record(tmp_path: Path) -> None:
    with ResultStore(tmp_path / "r.db") as store:
        with pytest.raises(CoordError):
            put(store, "e", "m", {}, 0, 0, {"outcome": "deadlock", "x": object()})
        assert store.records() == []


def test_stores_opened_at_once_on_a_new_file_all_see_the_whole_schema(tmp_path: Path) -> None:
    import threading

    for attempt in range(20):  # several openers race to create the tables
        path = tmp_path / f"race{attempt}.db"
        start, errors = threading.Barrier(6), []

        def open_store(path: Path = path, start: threading.Barrier = start,
                       errors: list[str] = errors) -> None:
            start.wait()
            try:
                with ResultStore(path, writable=True):
                    pass
            except CoordError as exc:
                errors.append(str(exc))

        threads = [threading.Thread(target=open_store) for _ in range(6)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert errors == [], errors[0]
