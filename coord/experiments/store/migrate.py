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
may be legacy or current (re-keying after the code gained settings). Without a target the
source is replaced by its converted copy (written aside, then renamed over it).
"""

from __future__ import annotations

import json
import os
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coord.errors import CoordError
from coord.experiments.episodes import Job, Resolver, Task
from coord.experiments.store.results import (
    TABLE,
    ResultStore,
    canonical_params,
    is_legacy,
    table_info,
)
from coord.experiments.sweep import Experiment, jobs, load_experiment, run_seed
from coord.presets import PRESET_KEY

TIMING = ("tpi_s", "tpi_std_s")
SOLVER_TIMING = ("build_s", "solve_median_s", "solve_p95_s", "solve_max_s")


def untimed(record: dict[str, Any]) -> dict[str, Any]:
    """A record without its wall-clock timings (what two runs of one episode share)."""
    out = {k: v for k, v in record.items() if k not in TIMING}
    if isinstance(out.get("solver"), dict):
        out["solver"] = {k: v for k, v in out["solver"].items() if k not in SOLVER_TIMING}
    return out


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


def migrate(source: str | Path, experiment_files: list[str], into: str | Path | None = None,
            *, skip_unclaimed: bool = False, keep_unclaimed: bool = False) -> Report:
    """Migrate `source` into `into` (None: in place); see the module docstring."""
    source = Path(source)
    experiments = [load_experiment(p) for p in experiment_files]
    rows, legacy = _source_rows(source)
    if keep_unclaimed and (legacy or skip_unclaimed):
        raise CoordError("keep_unclaimed needs a current (not legacy) source and no "
                         "skip_unclaimed", file=str(source))
    kept: list[dict[str, Any]] = []
    claims = _claims(experiments)
    resolver = Resolver()
    report = Report()
    out: list[tuple[dict[str, Any], Job, Task]] = []
    for row in rows:
        ident = (row["experiment"], row["method"], canonical_params(json.loads(row["params"])))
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
                report.skipped += 1
            elif keep_unclaimed:
                kept.append(row)
            else:
                report.problems.append(f"{what}: no given experiment file claims it")
            continue
        tasks = [resolver.resolve(j) for j in found]
        if len({t.key for t in tasks}) > 1:
            report.problems.append(f"{what}: claimed by {', '.join(j.experiment for j in found)}"
                                   " with different settings")
            continue
        out += [(row, j, t) for j, t in zip(found, tasks)]
    if report.problems:
        return report
    target = Path(into) if into is not None else source.with_name(source.name + ".migrating")
    if into is None:
        target.unlink(missing_ok=True)
    with ResultStore(target, writable=True) as store:
        seen = {r["key"]: untimed(r["record"]) for r in store.records()}
        for row, job, task in out:
            record = untimed(json.loads(row["record"]))
            if not same_record(seen.setdefault(task.key, record), record):
                report.problems.append(f"{row['experiment']} {row['method']} {row['params']} "
                                       f"run {row['run']}: its key {task.key[:12]} has a "
                                       f"different record in {target if into else source}")
        for row in kept:  # kept rows keep their key: it must not hold another record either
            record = untimed(json.loads(row["record"]))
            if not same_record(seen.setdefault(row["key"], record), record):
                report.problems.append(f"{row['experiment']} {row['method']} {row['params']} "
                                       f"run {row['run']} (kept as it is): its key "
                                       f"{row['key'][:12]} has a different record in "
                                       f"{target if into else source}")
        if report.problems:
            store.close()
            if into is None:
                target.unlink(missing_ok=True)
            return report
        for row, job, task in out:
            versions = json.loads(row["versions"]) if row.get("versions") else None
            if store.put(job.experiment, job.table, task.key, job.method, job.params,
                         task.settings, job.run, job.seed, json.loads(row["record"]),
                         created_at=row.get("created_at"), versions=versions,
                         git_rev=row.get("git_rev")):
                report.inserted += 1
            else:
                report.present += 1
        settings = _source_settings(source) if kept else {}
        for row in kept:
            versions = json.loads(row["versions"]) if row.get("versions") else None
            if store.put(row["experiment"], row["table_id"], row["key"], row["method"],
                         json.loads(row["params"]), settings[row["settings"]], row["run"],
                         row["seed"], json.loads(row["record"]), created_at=row.get("created_at"),
                         versions=versions, git_rev=row.get("git_rev")):
                report.kept += 1
            else:
                report.present += 1
        store.checkpoint()
    if into is None:  # the converted file replaces the source at once
        os.replace(target, source)
        for suffix in ("-wal", "-shm"):
            Path(str(source) + suffix).unlink(missing_ok=True)
            Path(str(target) + suffix).unlink(missing_ok=True)
    return report
