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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coord.errors import CoordError
from coord.experiments.episodes import Job, Resolver, Task
from coord.experiments.executors.task import DEFAULT_TIMEOUT_S
from coord.experiments.store.locking import BUSY_TIMEOUT_S, stale_claim
from coord.experiments.store.results import ResultStore
from coord.experiments.store.rows import (
    CLAIMS,
    INDEX,
    SCHEMA,
    SETTINGS,
    TABLE,
    Row,
    canonical_params,
    is_legacy,
    table_info,
)
from coord.experiments.sweep import Experiment, jobs, load_experiment, run_seed
from coord.presets import PRESET_KEY
from coord.sim.record import untimed

NEEDED = ("experiment", "method", "params", "run", "seed", "record")  # of every source row
CLAIM_STALE_S = 2 * DEFAULT_TIMEOUT_S + 600.0  # as a sweep judges another's claims


def same_record(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two untimed records agree on every field both have (a field a later version of
    the record format added is not a difference)."""
    return all(a[k] == b[k] for k in a.keys() & b.keys())


@dataclass
class Report:
    inserted: int = 0
    present: int = 0                     # already in the target with the same record
    skipped: int = 0                     # unclaimed rows left out (skip_unclaimed)
    kept: int = 0                        # unclaimed rows copied as they are (keep_unclaimed)
    problems: list[str] = field(default_factory=list)

    def summary(self) -> str:
        text = f"{self.inserted} rows migrated, {self.present} already there"
        text += f", {self.kept} unclaimed rows kept as they are" if self.kept else ""
        return text + (f", {self.skipped} unclaimed rows left out" if self.skipped else "")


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


def _claims(experiments: list[tuple[Experiment, Path]]
            ) -> dict[tuple[str, str, str], list[tuple[Experiment, Job]]]:
    """(name, method, params) -> the experiments and job templates (run 0) answering to it."""
    out: dict[tuple[str, str, str], list[tuple[Experiment, Job]]] = {}
    for exp, scenario_path in experiments:
        for job in jobs(exp, scenario_path, runs=1):  # presets expanded, as a sweep stores them
            for name in {exp.name, exp.table_id}:
                for params in _identities(job.params):
                    out.setdefault((name, job.method, params), []).append((exp, job))
    return out


def _identities(params: dict[str, Any]) -> set[str]:
    """The stored params a job answers to: its own, and the same without the preset's name
    (a row stored from the preset's keys written out; the expansion is the same settings)."""
    bare = {k: v for k, v in params.items() if k.rpartition(".")[2] != PRESET_KEY}
    return {canonical_params(params), canonical_params(bare)}


def _runs(experiments: list[tuple[Experiment, Path]], name: str) -> int:
    return next(e.runs for e, _ in experiments if e.name == name)


@dataclass
class Plan:
    """What a migration writes: the claimed rows with their new job and resolution, the
    unclaimed rows kept as they are and those left out."""

    out: list[tuple[dict[str, Any], Job, Task]] = field(default_factory=list)
    kept: list[dict[str, Any]] = field(default_factory=list)
    dropped: list[dict[str, Any]] = field(default_factory=list)
    report: Report = field(default_factory=Report)


def _plan(rows: list[dict[str, Any]], legacy: bool, experiments: list[tuple[Experiment, Path]],
          source: Path, skip_unclaimed: bool, keep_unclaimed: bool) -> Plan:
    if keep_unclaimed and (legacy or skip_unclaimed):
        raise CoordError("keep_unclaimed needs a current (not legacy) source and no "
                         "skip_unclaimed", file=str(source))
    missing = [c for c in NEEDED + (() if legacy else ("key", "table_id", "settings"))
               if rows and c not in rows[0]]
    if missing:
        raise CoordError(f"its {TABLE!r} table is not coord's (no column {', '.join(missing)})",
                         file=str(source))
    claims = _claims(experiments)
    resolver = Resolver()
    plan = Plan()
    for row in rows:
        try:
            params = canonical_params(json.loads(row["params"]))
            json.loads(row["record"])
        except (TypeError, ValueError, CoordError):
            raise CoordError(f"row {row['experiment']!r} run {row['run']}: params or record "
                             "is not coord's JSON", file=str(source)) from None
        ident = (row["experiment"], row["method"], params)
        found = []
        for exp, job in claims.get(ident, []):
            if row["seed"] == run_seed(exp.seed, row["run"]):
                found.append(Job(exp.name, exp.table_id, job.scenario_path, job.overrides,
                                 job.method, job.method_params, row["run"], row["seed"]))
        within = [j for j in found if j.run < _runs(experiments, j.experiment)]
        found = within or found  # runs past a file's count only where no file has them
        what = f"{row['experiment']} {row['method']} {row['params']} run {row['run']}"
        if not found:
            if skip_unclaimed:
                plan.report.skipped += 1
                plan.dropped.append(row)
            elif keep_unclaimed:
                plan.kept.append(row)
            else:
                plan.report.problems.append(f"{what}: no given experiment file claims it")
            continue
        tasks = [resolver.resolve(j) for j in found]
        if len({t.key for t in tasks}) > 1:
            plan.report.problems.append(f"{what}: claimed by "
                                        f"{', '.join(j.experiment for j in found)}"
                                        " with different settings")
            continue
        plan.out += [(row, j, t) for j, t in zip(found, tasks)]
    return plan


def _collisions(plan: Plan, seen: dict[str, dict[str, Any]], where: Path) -> list[str]:
    """Rows whose (new or kept) key already holds another record in `seen` (key -> untimed
    record, updated)."""
    problems = []
    for row, key, note in ([(r, t.key, "") for r, _, t in plan.out]
                           + [(r, r["key"], " (kept as it is)") for r in plan.kept]):
        record = untimed(json.loads(row["record"]))
        if not same_record(seen.setdefault(key, record), record):
            problems.append(f"{row['experiment']} {row['method']} {row['params']} run "
                            f"{row['run']}{note}: its key {key[:12]} has a different record "
                            f"in {where}")
    return problems


def _rows(plan: Plan, settings: dict[str, dict[str, Any]]) -> list[tuple[Row, bool]]:
    """The rows to write, each with whether it is a kept one."""
    def versions(row: dict[str, Any]) -> str | None:
        return row.get("versions")

    out = [(Row(job.experiment, job.table, task.key, job.method, job.params, task.settings,
                job.run, job.seed, json.loads(row["record"]), row.get("created_at"),
                versions(row), row.get("git_rev")), False) for row, job, task in plan.out]
    out += [(Row(row["experiment"], row["table_id"], row["key"], row["method"],
                 json.loads(row["params"]), settings[row["settings"]], row["run"], row["seed"],
                 json.loads(row["record"]), row.get("created_at"), versions(row),
                 row.get("git_rev")), True) for row in plan.kept]
    return out


def migrate(source: str | Path, experiment_files: list[str], into: str | Path | None = None,
            *, skip_unclaimed: bool = False, keep_unclaimed: bool = False) -> Report:
    """Migrate `source` into `into` (None: in place); see the module docstring."""
    source = Path(source)
    experiments = [load_experiment(p) for p in experiment_files]
    if into is None:
        return _in_place(source, experiments, skip_unclaimed, keep_unclaimed)
    rows, legacy = _source_rows(source)
    plan = _plan(rows, legacy, experiments, source, skip_unclaimed, keep_unclaimed)
    report = plan.report
    if report.problems:
        return report
    target = Path(into)
    with ResultStore(target, writable=True) as store:
        seen = {r["key"]: untimed(r["record"]) for r in store.records()}
        report.problems += _collisions(plan, seen, target)
        if report.problems:
            return report
        settings = _source_settings(source) if plan.kept else {}
        for row, kept in _rows(plan, settings):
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
    plan = _plan(rows, legacy, experiments, source, skip_unclaimed, keep_unclaimed)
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
    report.problems += _collisions(plan, seen, source)
    if report.problems:
        return report  # rolled back by the caller
    for row, _ in _rows(Plan(out=plan.out), {}):
        if row.insert(conn):
            report.inserted += 1
        else:
            report.present += 1
    report.kept = len(plan.kept)  # left where they are
    if legacy:
        conn.execute(f"DROP TABLE {TABLE}_legacy_migrating")
    conn.execute("COMMIT")
    return report
