"""`coord migrate` in place: inside the file, under one write transaction; what it does not
own is kept, a running sweep is never cut off, and misuse is one line with nothing changed."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest
from test_cli import _assert_user_error, call
from test_episodes import _legacy_db
from test_sweep import rows, write_experiment

from coord import cli


def _fresh(tmp_path: Path, capsys, runs: int = 2) -> tuple[str, Path]:
    exp = write_experiment(tmp_path, runs=runs)
    db = tmp_path / "fresh.db"
    assert cli.main(["sweep", exp, "--db", str(db), "--no-table"]) == 0
    capsys.readouterr()
    return exp, db


def _legacy(tmp_path: Path, capsys) -> tuple[str, Path, Path]:
    exp, fresh = _fresh(tmp_path, capsys)
    legacy = tmp_path / "legacy.db"
    _legacy_db(legacy, fresh)
    return exp, fresh, legacy


def _keys(db: Path) -> list[tuple[str, dict]]:
    return sorted((r["key"], r["record"]) for r in rows(db))


def test_in_place_keeps_the_tables_it_does_not_own(tmp_path, capsys):
    exp, fresh, legacy = _legacy(tmp_path, capsys)
    with sqlite3.connect(legacy) as conn:
        conn.execute("CREATE TABLE notes (line TEXT)")
        conn.execute("INSERT INTO notes VALUES ('mine')")
    rc, _, err = call(["migrate", str(legacy), exp], capsys)
    assert rc == 0, err
    assert _keys(legacy) == _keys(fresh)
    with sqlite3.connect(legacy) as conn:
        assert conn.execute("SELECT line FROM notes").fetchall() == [("mine",)]
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert tables == {"episodes", "claims", "settings", "notes"}


def test_in_place_follows_a_symlink(tmp_path, capsys):
    exp, fresh, legacy = _legacy(tmp_path, capsys)
    link = tmp_path / "link.db"
    link.symlink_to(legacy)
    rc, _, err = call(["migrate", str(link), exp], capsys)
    assert rc == 0, err
    assert link.is_symlink() and _keys(legacy) == _keys(fresh)


def test_in_place_is_refused_while_a_sweep_holds_live_claims(tmp_path, capsys):
    exp, fresh = _fresh(tmp_path, capsys)
    sleeper = subprocess.Popen(["sleep", "60"])  # a live process on this host holds a claim
    try:
        with sqlite3.connect(fresh) as conn:
            conn.execute("INSERT INTO claims VALUES ('k', 'o', ?, ?, ?)",
                         (os.uname().nodename, sleeper.pid, time.time()))
        before = fresh.read_bytes()
        rc, out, err = call(["migrate", str(fresh), exp], capsys)
        _assert_user_error(rc, out, err)
        assert "a sweep is running" in err and fresh.read_bytes() == before
    finally:
        sleeper.kill()
        sleeper.wait()
    rc, _, err = call(["migrate", str(fresh), exp], capsys)  # its claim is stale now
    assert rc == 0, err


def test_a_running_sweep_writes_into_the_migrated_file(tmp_path, capsys):
    """A sweep that has the store open while it is re-keyed in place keeps writing into the
    same file: nothing it stores afterwards is lost."""
    exp, fresh = _fresh(tmp_path, capsys)
    from coord.experiments.store.results import ResultStore

    with ResultStore(fresh) as open_store:  # the sweep's connection, opened before
        assert call(["migrate", str(fresh), exp], capsys)[0] == 0
        row = rows(fresh)[0]
        open_store.put("late", "late", "k-late", "vpfm", {}, {}, 0, 1, row["record"])
    assert any(r["experiment"] == "late" for r in rows(fresh))


def test_foreign_rows_are_one_line_and_nothing_changes(tmp_path, capsys):
    exp = write_experiment(tmp_path, runs=1)
    foreign = tmp_path / "foreign.db"
    with sqlite3.connect(foreign) as conn:
        conn.execute("CREATE TABLE episodes (id INTEGER, experiment TEXT, what TEXT)")
        conn.execute("INSERT INTO episodes VALUES (1, 'x', 'y')")
        conn.execute("CREATE TABLE other (v)")
    before = foreign.read_bytes()
    for extra in ([], ["--into", str(tmp_path / "into.db")]):
        rc, out, err = call(["migrate", str(foreign), exp, *extra], capsys)
        _assert_user_error(rc, out, err)
        assert "not coord's" in err and foreign.read_bytes() == before


def test_an_unwritable_file_is_one_line_and_leaves_nothing_behind(tmp_path, capsys):
    exp, _, legacy = _legacy(tmp_path, capsys)
    if shutil.which("chattr") is None or subprocess.run(
            ["chattr", "+i", str(legacy)], capture_output=True, check=False).returncode != 0:
        pytest.skip("no immutable files on this file system")
    try:
        rc, out, err = call(["migrate", str(legacy), exp], capsys)
        _assert_user_error(rc, out, err)
        assert "cannot migrate in place" in err
    finally:
        subprocess.run(["chattr", "-i", str(legacy)], check=True)
    assert sorted(p.name for p in tmp_path.iterdir() if "legacy" in p.name) == ["legacy.db"]


def test_a_failed_check_leaves_the_file_as_it_was(tmp_path, capsys):
    _, _, legacy = _legacy(tmp_path, capsys)
    other = write_experiment(tmp_path, name="other", runs=2, seed=99)
    before = legacy.read_bytes()
    rc, out, err = call(["migrate", str(legacy), other], capsys)
    _assert_user_error(rc, out, err)
    assert legacy.read_bytes() == before


def test_a_store_of_another_schema_is_refused_without_being_changed(tmp_path):
    from coord.errors import CoordError
    from coord.experiments.store.results import ResultStore

    other = tmp_path / "other.db"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE episodes (a, b)")
    with sqlite3.connect(other) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    with pytest.raises(CoordError, match="different schema"):
        ResultStore(other)
    with sqlite3.connect(other) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"


def test_a_store_in_a_read_only_folder_can_be_read(tmp_path, capsys):
    _, fresh = _fresh(tmp_path, capsys)
    folder = tmp_path / "ro"
    folder.mkdir()
    db = folder / "r.db"
    shutil.copy(fresh, db)
    if subprocess.run(["chattr", "+i", str(db), str(folder)], capture_output=True,
                      check=False).returncode != 0:
        pytest.skip("no immutable files on this file system")
    try:
        rc, out, err = call(["table", "--db", str(db)], capsys)
        assert rc == 0 and "| VPFM | 2 |" in out, err
    finally:
        subprocess.run(["chattr", "-i", str(db), str(folder)], check=True)
