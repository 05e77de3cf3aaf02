"""Content keys, experiment name vs table, and `coord migrate` of legacy databases."""

from __future__ import annotations

import dataclasses
import json
import sqlite3
from pathlib import Path

import pytest
from test_sweep import ANTIPODAL, rows, write_experiment

from coord import cli
from coord.controllers import base as controllers
from coord.experiments import episodes
from coord.experiments.episodes import Job, canonical_json, resolve
from coord.experiments.store.migrate import untimed
from coord.experiments.store.rows import LEGACY_SCHEMA, canonical_params
from coord.experiments.sweep import run_seed

ROOT = Path(__file__).resolve().parents[1]


def job(**kw) -> Job:
    base = {"experiment": "e", "table": "t", "scenario_path": str(ANTIPODAL),
            "overrides": {"t_max": 2.0}, "method": "vpfm", "method_params": {}, "run": 0,
            "seed": 7}
    return Job(**{**base, **kw})


def test_the_key_follows_the_resolved_settings_only() -> None:
    a = resolve(job())
    assert resolve(job(experiment="other", table="x", run=5)).key == a.key  # names, runs: no
    assert resolve(job(seed=8)).key != a.key
    assert resolve(job(overrides={"t_max": 3.0})).key != a.key
    assert resolve(job(method="vpf")).key != a.key
    # an override equal to the default is the same episode; a different value is not
    cfg = controllers.config_class("vpfm")()
    field = next(f.name for f in dataclasses.fields(cfg) if isinstance(getattr(cfg, f.name), bool))
    same = resolve(job(method_params={field: getattr(cfg, field)}))
    assert same.key == a.key
    assert resolve(job(method_params={field: not getattr(cfg, field)})).key != a.key
    # every scenario and config field is in the settings (defaults included)
    assert set(a.settings["config"]) == {f.name for f in dataclasses.fields(cfg)}
    assert a.settings["scenario"]["n_robots"] == 10 and a.settings["scenario"]["t_max"] == 2.0


def test_the_record_format_is_keyed(monkeypatch: pytest.MonkeyPatch) -> None:
    a = resolve(job()).key
    monkeypatch.setattr(episodes, "RECORD_FORMAT", episodes.RECORD_FORMAT + 1)
    assert resolve(job()).key != a


def test_a_new_config_field_changes_the_key(monkeypatch: pytest.MonkeyPatch) -> None:
    cls = controllers.config_class("vpfm")
    a = resolve(job()).key
    wider = dataclasses.make_dataclass("Wider", [("extra", int, dataclasses.field(default=0))],
                                       bases=(cls,), frozen=True)
    impl = controllers._REGISTRY["vpfm"][0]
    monkeypatch.setitem(controllers._REGISTRY, "vpfm", (impl, wider))
    assert resolve(job()).key != a  # never reused by code with more settings


def _legacy_db(path: Path, src: Path) -> None:
    """A legacy-format copy of the rows of `src` (what the old store wrote)."""
    conn = sqlite3.connect(str(path))
    conn.execute(LEGACY_SCHEMA)
    old = sqlite3.connect(str(src))
    cols = ("experiment", "method", "params", "run", "seed", "outcome", "robot_convergence",
            "t_conv_s", "dist_ratio", "tpi_s", "steps", "min_clearance_m", "record", "versions",
            "git_rev", "created_at")
    for row in old.execute(f"SELECT table_id, {', '.join(cols[1:])} FROM episodes"):
        conn.execute(f"INSERT INTO episodes ({', '.join(cols)}) VALUES "
                     f"({', '.join('?' * len(cols))})", row)
    conn.commit()
    conn.close()
    old.close()


def test_legacy_databases_are_refused_and_migrated(tmp_path: Path, capsys) -> None:
    exp = write_experiment(tmp_path, runs=3, radius="[0.1, 0.2]")
    fresh = tmp_path / "fresh.db"
    assert cli.main(["sweep", exp, "--db", str(fresh), "--no-table"]) == 0
    legacy = tmp_path / "legacy.db"
    _legacy_db(legacy, fresh)
    capsys.readouterr()
    for argv in (["sweep", exp, "--db", str(legacy)], ["table", "--db", str(legacy)]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "coord migrate" in err
    # an experiment that does not claim the rows: refused, nothing written
    other = write_experiment(tmp_path, name="other", runs=3)
    assert cli.main(["migrate", str(legacy), other]) == 2
    assert "no given experiment file claims it" in capsys.readouterr().err
    assert cli.main(["migrate", str(legacy), exp, "--into", str(tmp_path / "new.db")]) == 0
    assert "6 rows migrated" in capsys.readouterr().err
    assert cli.main(["migrate", str(legacy), exp]) == 0  # in place
    for db in (legacy, tmp_path / "new.db"):
        got = sorted(rows(db), key=lambda r: r["key"])
        ref = sorted(rows(fresh), key=lambda r: r["key"])
        assert [(r["key"], r["record"], r["settings"]) for r in got] == \
            [(r["key"], r["record"], r["settings"]) for r in ref]
        assert "0 episodes run, 6 already stored" in _sweep_err(capsys, exp, db)


def _sweep_err(capsys, exp: str, db: Path) -> str:
    assert cli.main(["sweep", exp, "--db", str(db), "--no-table"]) == 0
    return capsys.readouterr().err


def test_migrate_refuses_a_key_stored_with_another_record(tmp_path: Path, capsys) -> None:
    exp = write_experiment(tmp_path, runs=2)
    target = tmp_path / "target.db"
    assert cli.main(["sweep", exp, "--db", str(target), "--no-table"]) == 0
    legacy = tmp_path / "legacy.db"
    _legacy_db(legacy, target)
    with sqlite3.connect(str(legacy)) as conn:
        rec = json.loads(conn.execute("SELECT record FROM episodes WHERE run = 0").fetchone()[0])
        rec["steps"] += 1
        conn.execute("UPDATE episodes SET record = ? WHERE run = 0", (json.dumps(rec),))
    capsys.readouterr()
    assert cli.main(["migrate", str(legacy), exp, "--into", str(target)]) == 2
    assert "different record" in capsys.readouterr().err
    assert len(rows(target)) == 2


def test_experiments_of_one_table_share_it_and_their_common_episodes(tmp_path: Path,
                                                                      capsys) -> None:
    db = tmp_path / "r.db"
    a = write_experiment(tmp_path, name="a", runs=2)
    b = write_experiment(tmp_path, name="b", runs=3)
    for path in (a, b):
        Path(path).write_text(Path(path).read_text() + '\n')
        text = Path(path).read_text().replace('description', 'table = "tiny"\ndescription')
        Path(path).write_text(text)
    assert "2 episodes run" in _sweep_err(capsys, a, db)
    err = _sweep_err(capsys, b, db)
    assert "1 episodes run, 0 already stored, 2 taken from other experiments" in err
    assert {r["experiment"] for r in rows(db)} == {"a", "b"}
    assert cli.main(["table", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "VPFM" in ln)
    assert "| 3 |" in line  # 3 distinct episodes, the shared two counted once
    assert cli.main(["table", "--db", str(db), "--experiment", "a"]) == 0
    assert "| 2 |" in next(ln for ln in capsys.readouterr().out.splitlines() if "VPFM" in ln)


def test_paper_experiment_files_have_unique_names_and_known_tables() -> None:
    import tomllib

    names = {}
    for path in sorted((ROOT / "scenarios").glob("*/*.toml")):
        if path.parent.name == "examples":  # a user's first experiment compares with no table
            continue
        data = tomllib.loads(path.read_text())
        if "methods" not in data:
            continue
        assert data["name"] not in names, (path, names.get(data["name"]))
        names[data["name"]] = path
        assert data.get("table", data["name"]).startswith("table")
    assert len(names) >= 21


def test_legacy_params_still_identify_rows() -> None:
    j = job(method_params={"c_n": 1.0})
    assert canonical_params(j.params) == '{"t_max":2.0,"vpfm.c_n":1.0}'
    assert run_seed(7, 0) != run_seed(7, 1)


def test_a_file_naming_a_preset_claims_the_rows_stored_from_its_keys(tmp_path: Path,
                                                                     capsys) -> None:
    from coord import presets

    keys, scenario = presets.expand("vpfm", {"preset": "public_code"})
    explicit = "\n".join(f"{k} = {json.dumps(v)}" for k, v in keys.items() if k != "preset")
    exp = write_experiment(tmp_path, runs=2)
    grid = "".join(f"\n{k} = [{json.dumps(v)}]" for k, v in scenario.items())
    text = Path(exp).read_text().replace("t_max = [3.0]", "t_max = [3.0]" + grid)
    Path(exp).write_text(text + "\n[method_params.vpfm]\n" + explicit + "\n")
    db = tmp_path / "old.db"
    assert cli.main(["sweep", exp, "--db", str(db), "--no-table"]) == 0
    stored = rows(db)
    Path(exp).write_text(text + '\n[method_params.vpfm]\npreset = "public_code"\n')
    assert "0 episodes run, 2 already stored" in _sweep_err(capsys, exp, db)  # same keys
    assert cli.main(["migrate", str(db), exp]) == 0  # in place: the preset file claims them
    assert "2 rows migrated" in capsys.readouterr().err
    assert sorted((r["key"], r["record"]) for r in rows(db)) == \
        sorted((r["key"], r["record"]) for r in stored)


def test_migrate_keeps_unclaimed_rows_as_they_are_when_asked(tmp_path: Path, capsys) -> None:
    one = write_experiment(tmp_path, name="one", runs=2)
    two = write_experiment(tmp_path, name="two", runs=2, radius="[0.2]")
    db = tmp_path / "r.db"
    for exp in (one, two):
        assert cli.main(["sweep", exp, "--db", str(db), "--no-table"]) == 0
    before = sorted((r["experiment"], r["key"], canonical_json(untimed(r["record"])))
                    for r in rows(db))
    capsys.readouterr()
    assert cli.main(["migrate", str(db), one]) == 2  # "two" is claimed by no file given
    assert "no given experiment file claims it" in capsys.readouterr().err
    assert cli.main(["migrate", str(db), one, "--keep-unclaimed"]) == 0
    assert "2 rows migrated" in (err := capsys.readouterr().err)
    assert "2 unclaimed rows kept as they are" in err
    got = rows(db)
    assert sorted((r["experiment"], r["key"], canonical_json(untimed(r["record"])))
                  for r in got) == before
    assert {r["settings"]["scenario"]["radius"] for r in got if r["experiment"] == "two"} \
        == {0.2}
    assert cli.main(["migrate", str(db), one, "--keep-unclaimed", "--skip-unclaimed"]) == 2


def test_migrate_refuses_a_kept_row_whose_key_holds_another_record(tmp_path: Path,
                                                                    capsys) -> None:
    one = write_experiment(tmp_path, name="one", runs=1)
    db = tmp_path / "r.db"
    assert cli.main(["sweep", one, "--db", str(db), "--no-table"]) == 0
    with sqlite3.connect(db) as con:  # a row no file claims, under one's key, another record
        cols = [c[1] for c in con.execute("PRAGMA table_info(episodes)")]
        row = dict(zip(cols, con.execute("SELECT * FROM episodes").fetchone()))
        record = json.loads(row["record"])
        row.update(experiment="ghost", record=json.dumps({**record, "outcome": "collision"}))
        con.execute(f"INSERT INTO episodes ({', '.join(cols)}) VALUES "
                    f"({', '.join('?' * len(cols))})", [row[c] for c in cols])
    capsys.readouterr()
    assert cli.main(["migrate", str(db), one, "--keep-unclaimed"]) == 2
    assert "(kept as it is): its key" in capsys.readouterr().err
    assert {r["experiment"] for r in rows(db)} == {"one", "ghost"}  # nothing rewritten
