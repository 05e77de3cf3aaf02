"""Experiment names and tables become file names: only plain ones are accepted, and every
writer stays inside its output folder."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_cli import _assert_user_error, call
from test_sweep import ANTIPODAL

from coord.experiments.store.results import ResultStore

BAD = ["../README", "/tmp/escaped", "", ".hidden", "a/b", "nul\x00byte", "..", "x" * 101]


def _experiment(tmp_path: Path, name: str, table: str = "") -> str:
    path = tmp_path / "exp.toml"
    esc = name.replace("\\", "\\\\").replace('"', '\\"').replace("\x00", "\\u0000")
    path.write_text(f'name = "{esc}"\n' + (f'table = "{table}"\n' if table else "")
                    + f'scenario = "{ANTIPODAL}"\nmethods = ["vpfm"]\nruns = 1\nseed = 1\n')
    return str(path)


@pytest.mark.parametrize("name", BAD)
def test_a_name_that_is_no_plain_file_name_is_one_error_line(tmp_path, capsys, name):
    exp = _experiment(tmp_path, name)
    rc, out, err = call(["sweep", exp, "--db", str(tmp_path / "r.db")], capsys)
    _assert_user_error(rc, out, err)
    assert "name" in err and "plain file name" in err and str(exp) in err
    assert not (tmp_path / "r.db").exists() or ResultStore(tmp_path / "r.db").records() == []


def test_a_table_that_is_no_plain_file_name_is_refused_too(tmp_path, capsys):
    rc, out, err = call(["sweep", _experiment(tmp_path, "fine", table="../up"),
                         "--db", str(tmp_path / "r.db")], capsys)
    _assert_user_error(rc, out, err)
    assert "table" in err


def _store_with_table(db: Path, table: str) -> None:
    rec = {"outcome": "converged", "robot_convergence": 1.0, "t_conv_s": 1.0,
           "dist_ratio": 1.1, "tpi_s": 1e-4, "steps": 10, "min_clearance_m": 0.1}
    with ResultStore(db) as store:  # a store written by older code, or by hand
        store.put("old", table, "k0", "vpfm", {"radius": 0.1}, {}, 0, 1, rec)


@pytest.mark.parametrize("command", ["table", "report"])
def test_writers_refuse_a_stored_table_name_that_would_leave_the_folder(tmp_path, capsys,
                                                                       command):
    db, out = tmp_path / "r.db", tmp_path / "out" / "inner"
    _store_with_table(db, "../../escaped")
    before = sorted(p for p in tmp_path.rglob("*") if p != db and "r.db" not in p.name)
    rc, text, err = call([command, "--db", str(db), "--out", str(out)], capsys)
    _assert_user_error(rc, text, err)
    assert "plain file name" in err
    after = sorted(p for p in tmp_path.rglob("*") if p != db and "r.db" not in p.name)
    assert not (tmp_path / "escaped.md").exists() and not (tmp_path / "out" / "escaped.md").exists()
    assert [p for p in after if p not in before and p.is_file()] == []
