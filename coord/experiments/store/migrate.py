"""`coord migrate`: give the rows of a results database their content keys.

A source row is identified as the legacy store identified it: (experiment name, method,
canonical params, run, seed). The experiment files given claim the rows: an experiment claims
a row when the row's experiment is its `name` or its `table` (legacy files had one name, the
table), the method and params are those of one of its jobs, and the seed is its seed of that
run (a job naming a preset also claims the row stored with the preset's keys written out,
the same settings). The row then gets the key, settings and table of the current code's
resolution of that job (so migrating asserts that the stored record is what that resolution
runs; new settings with their defaults are taken to reproduce the old behaviour). Refused, with nothing written:
rows no experiment claims (unless `skip_unclaimed` leaves them out or `keep_unclaimed` copies
them as they are, keys and settings included: a current source only), rows claimed with
different keys, and
rows whose key is already in the target with a different record (timings aside). The source
may be legacy or current (re-keying after the code gained settings).

Without a target the source is migrated in place, in one write transaction on the file itself
(a symlink is followed): tables it does not own are kept, and it is refused while a sweep
holds live claims on the file, so a running sweep's results are never written elsewhere.
Rows that are not a coord episode table's, and files that cannot be written, are refused in
one line.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

from coord.errors import CoordError
from coord.experiments.executors.task import DEFAULT_TIMEOUT_S
from coord.experiments.store.locking import BUSY_TIMEOUT_S, stale_claim
from coord.experiments.store.migration_plan import (
    Plan,
    Report,
    collisions,
    plan_migration,
    rows_to_write,
)
from coord.experiments.store.results import ResultStore
from coord.experiments.store.rows import (
    CLAIMS,
    INDEX,
    SCHEMA,
    SETTINGS,
    TABLE,
    is_legacy,
    table_info,
)
from coord.experiments.sweep import Experiment, load_experiment
from coord.sim.record import untimed

CLAIM_STALE_S = 2 * DEFAULT_TIMEOUT_S + 600.0  # as a sweep judges another's claims


def _source_rows(path: Path) -> tuple[list[dict[str, Any]], bool]:
    if not path.is_file():
        raise CoordError("no such results database", file=str(path))
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        legacy = is_legacy(conn)
        if not legacy and not table_info(conn, TABLE):
            raise CoordError("holds no episode table", file=str(path))
        cur = conn.execute(f"SELECT * FROM {TABLE} ORDER BY rowid")
        names = [d[0] for d in cur.description]
        rows = [dict(zip(names, r)) for r in cur.fetchall()]
    except sqlite3.DatabaseError as exc:
        raise CoordError(f"not a usable SQLite results database: {exc}", file=str(path)) from None
    finally:
        conn.close()
    return rows, legacy


def _source_settings(path: Path) -> dict[str, dict[str, Any]]:
    """A current database's settings by id."""
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return {i: json.loads(j) for i, j in conn.execute("SELECT id, json FROM settings")}
    finally:
        conn.close()


def migrate(source: str | Path, experiment_files: list[str], into: str | Path | None = None,
            *, skip_unclaimed: bool = False, keep_unclaimed: bool = False) -> Report:
    """Migrate `source` into `into` (None: in place); see the module docstring."""
    source = Path(source)
    experiments = [load_experiment(p) for p in experiment_files]
    if into is None:
        return _in_place(source, experiments, skip_unclaimed, keep_unclaimed)
    rows, legacy = _source_rows(source)
    plan = plan_migration(rows, legacy, experiments, source, skip_unclaimed, keep_unclaimed)
    report = plan.report
    if report.problems:
        return report
    target = Path(into)
    with ResultStore(target, writable=True) as store:
        seen = {r["key"]: untimed(r["record"]) for r in store.records()}
        report.problems += collisions(plan, seen, target)
        if report.problems:
            return report
        settings = _source_settings(source) if plan.kept else {}
        for row, kept in rows_to_write(plan, settings):
            new = store.put(row.experiment, row.table_id, row.key, row.method, row.params,
                            row.settings, row.run, row.seed, row.record,
                            created_at=row.created_at,
                            versions=json.loads(row.versions_json) if row.versions_json
                            else None, git_rev=row.git_rev)
            if new:
                report.kept += kept
                report.inserted += not kept
            else:
                report.present += 1
        store.checkpoint()
    return report


def _in_place(source: Path, experiments: list[tuple[Experiment, Path]], skip_unclaimed: bool,
              keep_unclaimed: bool) -> Report:
    """The migration inside `source`, in one write transaction (see the module docstring)."""
    if not source.is_file():
        raise CoordError("no such results database", file=str(source))
    try:
        conn = sqlite3.connect(str(source), timeout=BUSY_TIMEOUT_S, isolation_level=None)
        conn.execute("BEGIN IMMEDIATE")  # the write lock: a sweep's next write waits for us
    except sqlite3.Error as exc:
        raise CoordError(f"cannot migrate in place: {exc} (--into writes another file)",
                         file=str(source)) from None
    try:
        return _migrate_locked(conn, source, experiments, skip_unclaimed, keep_unclaimed)
    except sqlite3.Error as exc:
        raise CoordError(f"cannot migrate in place: {exc}; nothing changed",
                         file=str(source)) from None
    finally:
        if conn.in_transaction:
            conn.rollback()
        conn.close()


def _migrate_locked(conn: sqlite3.Connection, source: Path,
                    experiments: list[tuple[Experiment, Path]], skip_unclaimed: bool,
                    keep_unclaimed: bool) -> Report:
    legacy = is_legacy(conn)
    if not legacy and not table_info(conn, TABLE):
        raise CoordError("holds no episode table", file=str(source))
    if not legacy and table_info(conn, "claims"):
        live = [r for r in conn.execute("SELECT owner, host, pid, claimed_at FROM claims")
                if not stale_claim(r, CLAIM_STALE_S)]
        if live:
            raise CoordError(f"a sweep is running on it ({len(live)} live claims); migrate "
                             "after it ends", file=str(source))
    cur = conn.execute(f"SELECT * FROM {TABLE} ORDER BY rowid")
    names = [d[0] for d in cur.description]
    rows = [dict(zip(names, r)) for r in cur.fetchall()]
    plan = plan_migration(rows, legacy, experiments, source, skip_unclaimed, keep_unclaimed)
    report = plan.report
    if report.problems:
        return report
    if legacy:
        conn.execute(f"ALTER TABLE {TABLE} RENAME TO {TABLE}_legacy_migrating")
        for ddl in (SCHEMA, CLAIMS, SETTINGS, INDEX):
            conn.execute(ddl)
    else:
        for row in [r for r, _, _ in plan.out] + plan.dropped:
            conn.execute(f"DELETE FROM {TABLE} WHERE experiment = ? AND key = ?",
                         (row["experiment"], row["key"]))
    kept_keys = {(r["experiment"], r["key"]) for r in plan.kept}
    seen = {k: untimed(json.loads(rec)) for e, k, rec in
            conn.execute(f"SELECT experiment, key, record FROM {TABLE}")
            if (e, k) not in kept_keys}
    report.problems += collisions(plan, seen, source)
    if report.problems:
        return report  # rolled back by the caller
    for row, _ in rows_to_write(Plan(out=plan.out), {}):
        if row.insert(conn):
            report.inserted += 1
        else:
            report.present += 1
    report.kept = len(plan.kept)  # left where they are
    if legacy:
        conn.execute(f"DROP TABLE {TABLE}_legacy_migrating")
    conn.execute("COMMIT")
    return report
